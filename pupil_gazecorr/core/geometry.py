"""Angular coordinates, rays and planes in the scene-camera frame.

Conventions (docs/architecture.md): OpenCV camera frame, origin at the scene camera's
centre, x right, y down, z forward, lengths in millimetres, angles in radians unless a
name ends in ``_deg``.

Angular coordinates (paper §3.2.1): θ = atan2(x, z), φ = atan2(y, z), d = ‖p‖.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import numpy.typing as npt

ArrayLike = npt.ArrayLike
FloatArray = npt.NDArray[np.float64]


class Plane(NamedTuple):
    """A plane in the camera frame.

    Attributes
    ----------
    point : ndarray, shape (3,)
        Any point of the plane (mm); for a screen, its centre.
    normal : ndarray, shape (3,)
        Unit normal pointing from the plane toward the camera (n · point < 0).
    """

    point: FloatArray
    normal: FloatArray


def _as3(p: ArrayLike) -> FloatArray:
    a = np.asarray(p, dtype=np.float64)
    if a.shape[-1] != 3:
        raise ValueError(f"expected points with 3 coordinates in the last axis, got {a.shape}")
    return a


def to_angular(p: ArrayLike) -> FloatArray:
    """Cartesian points (..., 3) → angular (..., 3) = (θ, φ, d)."""
    p = _as3(p)
    x, y, z = p[..., 0], p[..., 1], p[..., 2]
    return np.stack([np.arctan2(x, z), np.arctan2(y, z), np.linalg.norm(p, axis=-1)], axis=-1)


def from_angular(a: ArrayLike) -> FloatArray:
    """Angular (..., 3) = (θ, φ, d) → Cartesian points (..., 3).

    p = d · (tan θ, tan φ, 1) / ‖(tan θ, tan φ, 1)‖; only defined in front of the camera
    (|θ|, |φ| < 90°), which is where every scene-camera ray lies.
    """
    a = _as3(a)
    v = direction_from_angles(a[..., 0], a[..., 1])
    return v * a[..., 2:3]


def direction_from_angles(theta: ArrayLike, phi: ArrayLike) -> FloatArray:
    """Unit direction(s) with the given θ, φ (z > 0)."""
    t = np.tan(np.asarray(theta, dtype=np.float64))
    f = np.tan(np.asarray(phi, dtype=np.float64))
    v = np.stack(np.broadcast_arrays(t, f, np.ones_like(t + f)), axis=-1)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def normalize(v: ArrayLike) -> FloatArray:
    v = _as3(v)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def intersect_rays_plane(
    origins: ArrayLike, directions: ArrayLike, plane_point: ArrayLike, plane_normal: ArrayLike
) -> FloatArray:
    """Intersect rays with planes (all broadcastable, last axis 3).

    Returns the points (..., 3); NaN where a ray is parallel to its plane or meets it
    behind its origin (never a silent guess).
    """
    o, d = _as3(origins), _as3(directions)
    q, n = _as3(plane_point), _as3(plane_normal)
    denom = np.sum(d * n, axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.sum((q - o) * n, axis=-1) / denom
    bad = ~np.isfinite(s) | (s <= 0) | (np.abs(denom) < 1e-12)
    s = np.where(bad, np.nan, s)
    return o + d * s[..., None]


def reproject_onto_plane(angular: ArrayLike, plane_point: ArrayLike, plane_normal: ArrayLike
                         ) -> FloatArray:
    """Keep θ, φ and move d so the point lies on the plane (paper Eq. 3)."""
    a = _as3(angular)
    d = direction_from_angles(a[..., 0], a[..., 1])
    p = intersect_rays_plane(np.zeros(3), d, plane_point, plane_normal)
    return np.concatenate([a[..., :2], np.linalg.norm(p, axis=-1, keepdims=True)], axis=-1)


def rotation_from_rvec(rvec: ArrayLike) -> FloatArray:
    """Rodrigues vector (3,) → rotation matrix (3, 3), vectorised over leading axes."""
    r = np.asarray(rvec, dtype=np.float64)
    theta = np.linalg.norm(r, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        k = np.where(theta > 1e-15, r / theta, 0.0)
    kx, ky, kz = k[..., 0], k[..., 1], k[..., 2]
    zero = np.zeros_like(kx)
    kmat = np.stack(
        [np.stack([zero, -kz, ky], -1), np.stack([kz, zero, -kx], -1),
         np.stack([-ky, kx, zero], -1)], -2)
    th = theta[..., None]
    eye = np.broadcast_to(np.eye(3), kmat.shape)
    return eye + np.sin(th) * kmat + (1 - np.cos(th)) * (kmat @ kmat)


def plane_from_pose(rvec: ArrayLike, tvec: ArrayLike) -> Plane:
    """Plane of a planar object whose local z = 0 plane is posed by (rvec, tvec).

    The normal is the object's local z axis, flipped if needed to face the camera.
    """
    rot = rotation_from_rvec(rvec)
    t = np.asarray(tvec, dtype=np.float64).reshape(3)
    n = rot[:, 2].copy()
    if n @ t > 0:
        n = -n
    return Plane(t, n / np.linalg.norm(n))


def angular_error_deg(a: ArrayLike, b: ArrayLike) -> FloatArray:
    """Paper Eq. 7: ‖(θ_a, φ_a) − (θ_b, φ_b)‖ in degrees, for angular arrays (..., ≥2)."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    return np.degrees(np.linalg.norm(a[..., :2] - b[..., :2], axis=-1))


def look_at_normal(target: ArrayLike, origin: ArrayLike = (0.0, 0.0, 0.0)) -> FloatArray:
    """Unit normal of a plane through ``target`` that faces ``origin`` squarely."""
    return normalize(np.asarray(origin, dtype=np.float64) - _as3(target))


def tilt_deg(normal: ArrayLike, point: ArrayLike) -> FloatArray:
    """Angle between a plane's normal and the line from the plane point to the camera."""
    n = normalize(normal)
    los = normalize(-_as3(point))
    return np.degrees(np.arccos(np.clip(np.sum(n * los, axis=-1), -1.0, 1.0)))
