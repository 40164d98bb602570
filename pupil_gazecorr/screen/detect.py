"""Finding the layout's ArUco markers in a scene image, with sub-pixel corners.

:func:`detect_markers` runs OpenCV's ``ArucoDetector`` with settings tuned on rendered
frames and refines each corner as the intersection of the marker's fitted outer edges
(:func:`refine_corners_edges`).
"""

from __future__ import annotations

import threading
from typing import NamedTuple

import cv2
import numpy as np
import numpy.typing as npt

from ..core.camera import CameraModel
from .layout import MarkerLayout, _dictionary

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


class Detections(NamedTuple):
    """The layout's markers found in one image.

    Attributes
    ----------
    ids : ndarray (N,) int
        Marker IDs, in the layout's corner order (top-left, top-right, bottom-right, bottom-left).
    corners : ndarray (N, 4, 2) float64
        Each marker's corners in *distorted* pixels, ArUco order (marker's TL, TR, BR, BL).
    image_size : (width, height)
    other_ids : tuple of int
        Markers of the dictionary that are not in the layout (ignored).
    duplicate_ids : tuple of int
        Layout IDs seen more than once (dropped: which one is the screen's is unknowable).
    """

    ids: IntArray
    corners: FloatArray
    image_size: tuple[int, int]
    other_ids: tuple[int, ...] = ()
    duplicate_ids: tuple[int, ...] = ()

    @property
    def n_markers(self) -> int:
        return int(self.ids.size)


#: Detector settings tuned on rendered 1088 × 1080 frames (0.45–2 m, tilts to 45°, with
#: and without noise and blur; docs/screen.md): two adaptive-threshold windows, 5 and 25 px,
#: instead of OpenCV's three (3, 13, 23) find more markers in noisy frames (270 against
#: 263 of 320) in about 70 % of the time. OpenCV's own corner refinement is off:
#: :func:`refine_corners_edges` does better (0.14 px RMS against cornerSubPix's 0.63 px).
DEFAULT_DETECTOR_PARAMETERS: dict[str, float | int] = {
    "adaptiveThreshWinSizeMin": 5,
    "adaptiveThreshWinSizeMax": 25,
    "adaptiveThreshWinSizeStep": 20,
    "cornerRefinementMethod": int(cv2.aruco.CORNER_REFINE_NONE),
}

#: Corner refinements :func:`detect_markers` offers.
CORNER_REFINEMENTS = ("edges", "subpix", "none")


def detector_parameters(**overrides: float | int) -> cv2.aruco.DetectorParameters:
    """OpenCV DetectorParameters with this module's defaults and the given overrides."""
    params = cv2.aruco.DetectorParameters()
    for key, value in {**DEFAULT_DETECTOR_PARAMETERS, **overrides}.items():
        if not hasattr(params, key):
            raise ValueError(f"unknown ArUco detector parameter {key!r}")
        setattr(params, key, value)
    return params


_DETECTORS = threading.local()


def _detector(dictionary: str, overrides: tuple) -> cv2.aruco.ArucoDetector:
    # One detector per thread: OpenCV does not promise that detectMarkers is re-entrant.
    cache = getattr(_DETECTORS, "cache", None)
    if cache is None:
        cache = _DETECTORS.cache = {}
    key = (dictionary, overrides)
    det = cache.get(key)
    if det is None:
        det = cv2.aruco.ArucoDetector(_dictionary(dictionary), detector_parameters(**dict(overrides)))
        cache[key] = det
    return det


def _gray(image: npt.ArrayLike) -> npt.NDArray[np.uint8]:
    img = np.asarray(image)
    if img.ndim == 3 and img.shape[2] == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    elif img.ndim == 3 and img.shape[2] == 1:
        img = img[..., 0]
    elif img.ndim != 2:
        raise ValueError(f"expected a BGR (H, W, 3) or grayscale (H, W) image, got shape {img.shape}")
    if img.dtype != np.uint8:
        raise ValueError(f"expected a uint8 image, got dtype {img.dtype}")
    return img


def detect_markers(image: npt.ArrayLike, layout: MarkerLayout | None = None,
                   camera: CameraModel | None = None, refine: str = "edges",
                   **detector_overrides: float | int) -> Detections:
    """Find the layout's ArUco markers in a BGR or grayscale uint8 image.

    Parameters
    ----------
    image : ndarray (H, W, 3) BGR or (H, W) gray, uint8
    layout : MarkerLayout, optional
        Which dictionary and IDs to look for (default: :meth:`MarkerLayout.default`).
    camera : CameraModel, optional
        With it, the ``"edges"`` refinement fits the marker sides as straight lines in
        undistorted coordinates (exact); without it, in pixels (sides bend slightly).
    refine : "edges" | "subpix" | "none"
        Corner refinement: ``"edges"`` (default; :func:`refine_corners_edges`, two passes),
        ``"subpix"`` (OpenCV's cornerSubPix, 5 px window), ``"none"``.
    **detector_overrides
        ``cv2.aruco.DetectorParameters`` fields to change (see :data:`DEFAULT_DETECTOR_PARAMETERS`).
    """
    if refine not in CORNER_REFINEMENTS:
        raise ValueError(f"refine must be one of {CORNER_REFINEMENTS}, got {refine!r}")
    layout = MarkerLayout.default() if layout is None else layout
    gray = _gray(image)
    if refine == "subpix":
        detector_overrides = {"cornerRefinementMethod": int(cv2.aruco.CORNER_REFINE_SUBPIX),
                              "cornerRefinementWinSize": 5, **detector_overrides}
    det = _detector(layout.dictionary, tuple(sorted(detector_overrides.items())))
    corners, found_ids, _rejected = det.detectMarkers(gray)
    size = (int(gray.shape[1]), int(gray.shape[0]))
    if found_ids is None or len(found_ids) == 0:
        return Detections(np.zeros(0, np.int64), np.zeros((0, 4, 2)), size)
    ids: IntArray = np.array(found_ids, dtype=np.int64).ravel()
    found = np.asarray(corners, dtype=np.float64).reshape(-1, 4, 2)
    index = {m: k for k, m in enumerate(layout.ids)}
    role = np.array([index.get(int(i), -1) for i in ids])
    others = tuple(sorted({int(i) for i in ids[role < 0]}))
    uniq, counts = np.unique(ids[role >= 0], return_counts=True)
    dups = tuple(int(i) for i in uniq[counts > 1])
    keep = (role >= 0) & ~np.isin(ids, dups)
    order = np.argsort(role[keep], kind="stable")
    found = found[keep][order]
    if refine == "edges" and len(found):
        # Two passes: the second samples the edges around the first pass's better corners.
        for _ in range(2):
            found = refine_corners_edges(gray, found, camera, bits=layout.bits)
    return Detections(ids[keep][order], found, size, others, dups)


_EDGE_SAMPLES = 12   # samples along each side, between 15 % and 85 % of its length
_PROFILE_SAMPLES = 17  # samples across the edge
_UNDISTORT_FAST = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 30, 1e-10)


def refine_corners_edges(gray: npt.NDArray[np.uint8], corners: FloatArray,
                         camera: CameraModel | None = None, bits: int = 4) -> FloatArray:
    """Sub-pixel marker corners as intersections of the four fitted outer edges.

    Each side of a marker's black square is a clean step to the white quiet zone along
    its whole length. Along each side, 12 grey-level profiles across the edge (a window
    of ±0.45 cell, so neither the inner bits nor the bezel enter) give the edge position
    as the centroid of the dark→bright gradient; a total-least-squares line through them
    (in undistorted coordinates when ``camera`` is given, where the side is straight)
    meets its neighbours at the corners. Uses ~50 edge points per corner where cornerSubPix
    uses one neighbourhood that the inner bits bias.

    Parameters
    ----------
    gray : uint8 image (H, W)
    corners : (N, 4, 2) initial corners, ArUco order
    camera : CameraModel, optional
    bits : int
        Marker data bits per side (the black border is one cell: side / (bits + 2)).

    Returns
    -------
    (N, 4, 2) refined corners; a corner whose refinement failed or moved by more than half
    a cell keeps its input value.
    """
    corners = np.asarray(corners, dtype=np.float64)
    out = corners.copy()
    n = corners.shape[0]
    if n == 0:
        return out
    a = corners
    side = np.roll(corners, -1, axis=1) - a          # side k runs from corner k to k+1
    length = np.linalg.norm(side, axis=-1)
    if np.any(length < 1e-6):
        return out
    t = side / length[..., None]
    nrm = np.stack([t[..., 1], -t[..., 0]], -1)
    mid = a + side / 2
    flip = np.sum(nrm * (mid - corners.mean(axis=1, keepdims=True)), -1) < 0
    nrm[flip] *= -1                                   # outward, toward the quiet zone
    cell = length.mean(axis=1, keepdims=True) / (bits + 2)
    half = np.clip(0.45 * cell, 1.0, 4.0)           # (N, 1) px
    s = np.linspace(0.15, 0.85, _EDGE_SAMPLES)
    o = np.linspace(-1.0, 1.0, _PROFILE_SAMPLES)
    base = a[:, :, None, :] + side[:, :, None, :] * s[None, None, :, None]      # (N,4,S,2)
    off = o[None, None, :] * half[:, :, None]                                    # (N,1,K)
    pts = base[:, :, :, None, :] + nrm[:, :, None, None, :] * off[:, :, None, :, None]
    prof = np.empty((n, 4, _EDGE_SAMPLES, _PROFILE_SAMPLES), np.float32)
    h, w_img = gray.shape
    for i in range(n):
        # Bilinear samples from a float copy of this marker's box only (sampling the
        # uint8 image would round the profiles to integer grey levels).
        p = pts[i]
        x0 = int(min(max(np.floor(p[..., 0].min()) - 1, 0), w_img - 1))
        y0 = int(min(max(np.floor(p[..., 1].min()) - 1, 0), h - 1))
        x1 = int(min(max(np.ceil(p[..., 0].max()) + 2, x0 + 1), w_img))
        y1 = int(min(max(np.ceil(p[..., 1].max()) + 2, y0 + 1), h))
        roi = gray[y0:y1, x0:x1].astype(np.float32)
        mx = (p[..., 0] - x0).reshape(1, -1).astype(np.float32)
        my = (p[..., 1] - y0).reshape(1, -1).astype(np.float32)
        prof[i] = cv2.remap(roi, mx, my, cv2.INTER_LINEAR,
                            borderMode=cv2.BORDER_REPLICATE).reshape(4, _EDGE_SAMPLES, -1)
    grad = np.clip(np.diff(prof, axis=-1), 0.0, None)   # dark inside → bright outside
    oc = (o[1:] + o[:-1]) / 2
    wsum = grad.sum(-1)
    pos = (grad * oc).sum(-1) / np.where(wsum > 0, wsum, 1.0)
    ok = wsum > 10.0  # a real edge: at least 10 grey levels of contrast
    edge = base + nrm[:, :, None, :] * (pos * half[:, :, None])[..., None]
    if camera is not None:
        und = cv2.undistortPoints(edge.reshape(-1, 1, 2), camera.camera_matrix, camera.dist_coefs,
                                  None, None, None, _UNDISTORT_FAST).reshape(edge.shape)
    else:
        und = edge
    # Total-least-squares line per side, closed form (principal axis of the 2×2 scatter).
    wgt = ok.astype(np.float64)
    cnt = wgt.sum(-1)
    c = (und * wgt[..., None]).sum(-2) / np.maximum(cnt, 1.0)[..., None]
    dx = (und[..., 0] - c[..., None, 0]) * wgt
    dy = (und[..., 1] - c[..., None, 1]) * wgt
    sxx, syy, sxy = (dx * dx).sum(-1), (dy * dy).sum(-1), (dx * dy).sum(-1)
    th = 0.5 * np.arctan2(2 * sxy, sxx - syy)
    nx, ny = -np.sin(th), np.cos(th)
    lines = np.stack([nx, ny, -(nx * c[..., 0] + ny * c[..., 1])], -1)
    good = cnt >= 4
    # Corner k is where side k−1 (corner k−1 → k) meets side k (corner k → k+1).
    x = np.cross(np.roll(lines, 1, axis=1), lines)
    with np.errstate(divide="ignore", invalid="ignore"):
        xy = x[..., :2] / x[..., 2:3]
    if camera is not None:
        pts3 = np.concatenate([xy.reshape(-1, 2), np.ones((n * 4, 1))], axis=1)
        ok3 = np.all(np.isfinite(pts3), axis=1)
        ref = np.full((n * 4, 2), np.nan)
        if ok3.any():
            proj, _ = cv2.projectPoints(pts3[ok3].reshape(-1, 1, 3), np.zeros(3), np.zeros(3),
                                        camera.camera_matrix, camera.dist_coefs)
            ref[ok3] = proj.reshape(-1, 2)
        ref = ref.reshape(n, 4, 2)
    else:
        ref = xy
    move = np.linalg.norm(ref - corners, axis=-1)
    use = good & np.roll(good, 1, axis=1) & np.isfinite(move) & (move < 0.5 * cell)
    out[use] = ref[use]
    return out

