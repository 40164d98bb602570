"""The correction pipeline (docs/design.md#pipeline): gaze pixel + screen plane + profile → corrected gaze.

Per sample::

    pixel → undistort → ray → ∩ plane = g → ġ = (θ, φ, d) → ġ + ρ → re-project onto the
    plane (paper Eq. 3) = ġ' → CorNN(n, ġ') = ṫ → 3D on the plane → distorted pixel, screen mm

Two forms share one geometry: :meth:`GazeCorrector.correct` (one sample, pure-Python
float maths around one onnxruntime call, for the streaming path: it never raises on a bad
sample, it returns a status) and :meth:`GazeCorrector.correct_batch` (vectorised numpy,
one onnxruntime call for all samples). Pixels ↔ rays go through :mod:`.undistort`.

Statuses (:class:`~.records.CorrectionStatus`)
----------------------------------------------
``corrected``       pose younger than ``fresh_s`` (or given with the sample)
``stale_pose``      corrected with the last pose, older than ``fresh_s`` but within ``max_age_s``
``fallback_plane``  no usable pose: corrected with the configured ``fallback`` plane
``no_screen``       no usable pose and no fallback: raw gaze passed through
``not_worn``        the glasses are not worn: raw gaze passed through
``invalid_gaze``    NaN or outside the image: raw values passed through
``off_plane``       the gaze ray misses the plane (parallel or behind): raw passed through
``model_failed``    the model gave NaN/±inf (or raised): raw passed through, never a
                    corrected status without finite values

The pose age policy is :class:`~.pose_age.PoseAgePolicy` (``GazeCorrector.pose_age``): the
live paths age the tracker's latest pose against each sample's time;
:meth:`GazeCorrector.correct_batch` with ``pose_timestamps_ns`` ages the poses it is given
(offline correction).

Per-wearer geometry and error field (profile schema v2, v3)
-----------------------------------------------------------
A profile with a ``geometry`` (:mod:`.geometry`) inserts the physics stage after the
plane intersection: the wearer's own eye, gain, bias and error field inverted onto the
plane. The inversion does not depend on the plane, so it is tabulated per pixel on the
undistortion table's grid (the eye-ray directions (dx, dy), built once per profile): per
sample it costs one more bilinear look-up and a ray–plane intersection. Stage
``physics`` takes that as the corrected gaze and calls no net; ``physics+net`` then runs
the learned stage (:mod:`.learned`, model kind ``cornn_wearer``) on it; ``physics+cornn``
re-expresses it as the nominal wearer's gaze, then ρ and CorNN as above.

Uncertainty (``uncertainty_deg``)
---------------------------------
A 2D radius holding the true target with probability 68 % (:mod:`.uncertainty`, the one
definition): ``c·sqrt(k²·(r²(w) + JΣJᵀ) + σ_pose²)`` — the wearer's held-out residual at
this distance, the fit's covariance at this gaze direction and distance (tabulated per
pixel like the directions), the calibration factor of this kind of correction, and the
screen pose's depth uncertainty through the parallax of the device's eye offset from its
camera, ≈ baseline · σ_d / d² (the registry's baseline: 46.7 mm for Pupil Invisible,
13.7 mm for Neon; :mod:`.planes`). Without a profile's error model the CorNN card's
per-distance error stands for ``r²`` (:func:`card_error_model`).

Thread safety: one corrector may be used from several threads (the model's per-sample
buffers are locked; the tracker replaces its pose in one assignment), but calls serialise
on the model. ρ is fixed for a corrector's life: :meth:`GazeCorrector.with_profile` makes
another one that shares the table, the model and the tracker. The model is one reference
(:attr:`GazeCorrector.cornn`): setting it rebuilds the per-sample path, so both paths always
run the same net.

:func:`pupil_gazecorr.correction.assembly.assemble_correction` is how the package's entry
points build one (device, camera, models, profile and layout chosen in one place).
"""

from __future__ import annotations

import copy
import dataclasses
import math
import os
import time
from bisect import bisect_left
from collections.abc import Callable, Mapping, Sequence
from typing import Any, cast

import numpy as np
import numpy.typing as npt

from ..core.camera import CameraModel
from ..core.device import DeviceGeometry, DeviceSpec, device_spec
from ..core.geometry import Plane
from ..models import contract as mc
from ..models.loading import OnnxModel, load_model
from ..screen.layout import MarkerLayout
from ..screen.pose import PoseLike, is_pose, pose_usable
from ..screen.tracker import ScreenTracker
from .geometry import (
    WearerGeometry,
    eye_directions,
    intersect_eye_rays,
    perturbed_corrector,
    reexpress_nominal,
)
from .learned import conditioning
from .planes import PlaneContext, PlaneSource, plane_context
from .pose_age import PoseAgePolicy
from .profiles import Profile
from .records import RECORD_DTYPE, CorrectionRecord, CorrectionStatus, raw_record
from .uncertainty import (
    K_W_RANGE,
    W_RANGE,
    ErrorModel,
    KFactor,
    as_k,
    is_knots,
    k_at,
    radius_factor,
    variance_tables,
)
from .undistort import LUT_PAD, LUT_STEP, LensTable

FloatArray = npt.NDArray[np.float64]
#: A CorNN as a function of contract arrays: (N, 6) → (N, 3) (an analytic oracle in tests).
ContractFn = Callable[[npt.NDArray[np.float32]], npt.ArrayLike]
#: Where a CorNN comes from: a file, a loaded model, a contract function, or the bundled one.
ModelSource = str | os.PathLike[str] | OnnxModel | ContractFn | None
#: What ``correct_batch`` takes as its planes: one for all, N arrays, or one per sample.
BatchPlanes = PlaneSource | Sequence[PlaneSource | None] | None

S = CorrectionStatus
_NAN = float("nan")


def _is_per_sample(planes: object, n: int) -> bool:
    """Whether ``planes`` is a sequence of N per-sample poses/planes (vs one pose)."""
    if not isinstance(planes, (list, tuple)) or isinstance(planes, Plane) or is_pose(planes) \
            or len(planes) != n:
        return False  # (a Plane and a pose are NamedTuples: tuples, but one plane)
    return all(p is None or isinstance(p, Plane) or is_pose(p) for p in planes)


class GazeCorrector:
    """Corrects gaze pixels against a screen plane with CorNN and a wearer offset ρ.

    Parameters
    ----------
    camera : CameraModel
        The unit's scene camera.
    cornn : path, OnnxModel or callable, optional
        The CorNN; ``None`` loads the bundled one of ``device``. Any callable mapping
        (N, 6) → (N, 3) with the contract's units is accepted (tests pass an analytic oracle
        this way).
    device : DeviceSpec or str
        The glasses (``core.device``): whose bundled CorNN ``None`` means, and whose eye
        baseline the pose-uncertainty term uses.
    profile : Profile, optional
        The wearer profile; its ``rho_rad`` is added before re-projection. Default ρ = 0.
        A profile with a ``geometry`` (schema v2) adds the physics stage; with stage
        ``physics`` the geometry's bias is the wearer offset and ρ is not applied (no net
        runs), with ``physics+cornn`` ρ is added after the re-expression as usual.
    layout : MarkerLayout, optional
        The screen's marker layout; stored for the callers that detect poses.
    fallback : Plane or pose, optional
        The plane to use when no fresh pose is known (status ``fallback_plane``).
    fresh_s, max_age_s : float
        Pose age limits for ``corrected`` and ``stale_pose`` (seconds):
        :class:`~.pose_age.PoseAgePolicy`.
    rho_rad : (float, float), optional
        ρ directly, overriding the profile's.
    tracker : ScreenTracker, optional
        Where the latest screen pose is kept (default: a tracker of its own); the drop-in
        shares one with its background pose estimation.
    learned : path, OnnxModel or callable, optional
        The learned stage (model kind ``cornn_wearer``) a ``physics+net`` profile runs;
        without one such a profile corrects with its physics stage (``stage_note`` says so).
    uncertainty_k : mapping, optional
        The calibration factors of the stated radius per kind of correction (the cohort
        prior's, :mod:`.prior`), for error models that do not carry their own.

    Examples
    --------
    >>> corr = GazeCorrector(CameraModel.invisible_default(), device="invisible")  # doctest: +SKIP
    >>> corr.update_pose(pose, timestamp_ns=frame_ts)                # doctest: +SKIP
    >>> rec = corr.correct(612.0, 540.0, timestamp_ns=gaze_ts)       # doctest: +SKIP
    >>> rec.status, rec.x, rec.y                                     # doctest: +SKIP
    """

    def __init__(self, camera: CameraModel, cornn: ModelSource = None, *,
                 device: DeviceSpec | str, profile: Profile | None = None,
                 layout: MarkerLayout | None = None, fallback: PlaneSource | None = None,
                 fresh_s: float = 0.2, max_age_s: float = 1.0,
                 rho_rad: tuple[float, float] | None = None,
                 tracker: ScreenTracker | None = None, learned: ModelSource = None,
                 uncertainty_k: Mapping[str, Any] | None = None) -> None:
        if not isinstance(camera, CameraModel):
            raise TypeError(f"camera must be a CameraModel, got {type(camera).__name__}")
        self.camera = camera
        self.device = device_spec(device)
        self.layout = layout
        self.pose_age = PoseAgePolicy(fresh_s, max_age_s)
        self.tracker = tracker if tracker is not None else ScreenTracker(self.camera, layout)
        self.lens = LensTable(self.camera)
        self._baseline_mm = self.device.geometry.baseline_mm
        self._cornn = self._load_cornn(cornn)
        self._learned = self._load_learned(learned)
        self.uncertainty_k = dict(uncertainty_k or {})
        self.fallback = fallback
        self._fallback = None if fallback is None else self._ctx(fallback)
        # one-entry caches of prepared planes: callers often repeat a pose
        self._tracked: tuple[object, PlaneContext | None] = (None, None)
        self._adhoc: tuple[object, PlaneContext | None] = (None, None)
        self._set_profile(profile, rho_rad)

    def _load_cornn(self, cornn: ModelSource) -> OnnxModel | ContractFn:
        if cornn is None or isinstance(cornn, (str, os.PathLike, OnnxModel)):
            return load_model(cornn, "cornn", self.device)
        if callable(cornn):
            return cornn
        raise TypeError(f"cornn must be a path, an OnnxModel or a callable, got {type(cornn)!r}")

    def _load_learned(self, model: ModelSource) -> OnnxModel | ContractFn | None:
        if model is None:
            return None
        if isinstance(model, (str, os.PathLike, OnnxModel)):
            return load_model(model, mc.KIND_WEARER, self.device)
        if callable(model):
            return model
        raise TypeError(f"learned must be a path, an OnnxModel or a callable, got {type(model)!r}")

    @property
    def learned(self) -> OnnxModel | ContractFn | None:
        """The learned stage a ``physics+net`` profile runs (None: none loaded)."""
        return self._learned

    @property
    def cornn(self) -> OnnxModel | ContractFn:
        """The CorNN both paths run (per sample and batch): one reference."""
        return self._cornn

    @cornn.setter
    def cornn(self, model: ModelSource) -> None:
        self._cornn = self._load_cornn(model)
        self._set_profile(self.profile, self._rho if self._rho_given else None)

    @property
    def model_sd_deg(self) -> float:
        """The RMS angular error the CorNN's card states (NaN when it states none)."""
        sd = self._cornn.residual_sd_deg() if isinstance(self._cornn, OnnxModel) else None
        return _NAN if sd is None else float(sd)

    @property
    def fresh_ns(self) -> int:
        return self.pose_age.fresh_ns

    @property
    def max_age_ns(self) -> int:
        return self.pose_age.max_age_ns

    def _set_profile(self, profile: Profile | None, rho_rad: tuple[float, float] | None) -> None:
        self.profile = profile
        self._rho_given = rho_rad is not None
        if rho_rad is None:
            rho_rad = profile.rho_rad if profile is not None else (0.0, 0.0)
        self._rho = (float(rho_rad[0]), float(rho_rad[1]))
        geom = None if profile is None else profile.geometry
        trained = getattr(self._cornn, "geometry", None)
        if geom is not None and geom.stage == "physics+cornn" and isinstance(trained, DeviceGeometry):
            # re-express as the wearer the net was trained for (model contract v2; v1: nominal)
            geom = dataclasses.replace(geom, nominal=geom.nominal.replace(eye_mm=trained.eye_mm))
        #: Why the stage run differs from the profile's (None: as the profile says).
        self.stage_note: str | None = None
        if geom is not None and geom.stage == "physics+net" and self._learned is None:
            geom = dataclasses.replace(geom, stage="physics")
            self.stage_note = ("the profile's stage physics+net needs the learned stage "
                               "(a cornn_wearer model), none is loaded: physics alone corrects")
        self._geometry: WearerGeometry | None = geom
        self._error = self._error_model(profile, geom)
        k = self._error.k if self._error.k is not None else self.uncertainty_k.get(self._error.kind)
        self._k: KFactor = (1.0, 0.0, 0.0) if k is None else as_k(k)
        self._tables: dict[str, FloatArray] | None = None
        self._fast: Callable | None = None

    @property
    def geometry(self) -> WearerGeometry | None:
        """The wearer's geometry the physics stage inverts (None: ρ and CorNN alone)."""
        return self._geometry

    @property
    def stage(self) -> str:
        """What corrects: ``cornn`` (ρ and CorNN), or the geometry's stage (``physics``,
        ``physics+net``, ``physics+cornn``)."""
        return "cornn" if self._geometry is None else self._geometry.stage

    @property
    def uses_net(self) -> bool:
        """Whether CorNN runs per sample (not with a ``physics`` or ``physics+net`` geometry)."""
        return self._geometry is None or self._geometry.stage == "physics+cornn"

    @property
    def error_model(self) -> ErrorModel:
        """What the stated uncertainty is made of (:mod:`.uncertainty`)."""
        return self._error

    @property
    def uncertainty_factor(self) -> KFactor:
        """The calibration ``k(w) = k₀ + k₁·(w − 1) + k₂·(w − 1)²`` in use as (k₀, k₁, k₂)
        ((1, 0, 0): not calibrated)."""
        return self._k

    def _error_model(self, profile: Profile | None, geom: WearerGeometry | None) -> ErrorModel:
        """The profile's error model; for an older profile, one from its numbers; without
        a profile, the CorNN card's."""
        if profile is not None and profile.uncertainty is not None:
            return profile.uncertainty
        if geom is not None and geom.stage != "physics+cornn":
            r = geom.fit.get("residual_rms_deg")
            ms = 2.0 * float(r) ** 2 if isinstance(r, (int, float)) and math.isfinite(r) else _NAN
            kind = "geometry+field" if geom.has_field else "geometry"
            return ErrorModel.constant(kind, ms, source={
                "residual": "the fit's residual RMS per axis (a profile without an error model)"})
        if profile is not None and (profile.validation.get("mean_error_deg") is not None
                                    or profile.validation_sd_deg is not None):
            m = profile.validation.get("mean_error_deg")
            sd = profile.validation_sd_deg
            m = float(m) if isinstance(m, (int, float)) and math.isfinite(m) else 0.0
            kind = "geometry+cornn" if geom is not None else "cornn+calnn"
            return ErrorModel.constant(kind, m * m + (sd or 0.0) ** 2, source={
                "residual": "the profile's validation mean and SD (no error model)"})
        return card_error_model(self._cornn, "geometry+cornn" if geom is not None else
                                "cornn+calnn" if profile is not None else "cornn")

    def _wearer_tables(self) -> dict[str, FloatArray]:
        """The per-pixel tables of this profile on the undistortion table's grid (flat):
        ``dx``, ``dy`` (the eye-ray directions of the physics stage) and ``A``, ``B``, ``C``
        (the covariance term of the uncertainty, ``A + B·w + C·w²``). Built on first use."""
        if self._tables is None:
            xs, ys = self.lens.flat
            tab: dict[str, FloatArray] = {}
            g = self._geometry
            if g is not None:
                d = eye_directions(xs, ys, g.eye_mm, g.gain, g.bias_rad, g.z0_mm, g.error_field)
                tab["dx"], tab["dy"] = d[:, 0].copy(), d[:, 1].copy()
            if g is not None and self._error.has_covariance and g.stage != "physics+cornn":
                tab["A"], tab["B"], tab["C"] = variance_tables(
                    perturbed_corrector(g), g.parameters(), self._error, (xs, ys),
                    self.lens.shape, LUT_STEP)
            self._tables = tab
        return self._tables

    def with_profile(self, profile: Profile | None, rho_rad: tuple[float, float] | None = None
                     ) -> GazeCorrector:
        """The same corrector (camera, model, table, tracker, fallback) for another wearer.

        ``rho_rad`` overrides the profile's ρ (as in the constructor).
        """
        other = copy.copy(self)
        other._set_profile(profile, rho_rad)
        return other

    def with_learned(self, model: ModelSource) -> GazeCorrector:
        """The same corrector with another learned stage (``cornn_wearer``; None: none)."""
        other = copy.copy(self)
        other._learned = other._load_learned(model)
        other._set_profile(self.profile, self._rho if self._rho_given else None)
        return other

    def with_rho(self, rho_rad: tuple[float, float]) -> GazeCorrector:
        """The same corrector with another ρ (and this one's profile otherwise)."""
        return self.with_profile(self.profile, rho_rad)

    @property
    def rho_rad(self) -> tuple[float, float]:
        """The wearer offset ρ (θ, φ) in radians added before re-projection."""
        return self._rho

    # --- poses --------------------------------------------------------------------------
    def _ctx(self, pose: PlaneSource) -> PlaneContext:
        return plane_context(pose, float(self.camera.camera_matrix[0, 0]), self._baseline_mm)

    def update_pose(self, pose: PoseLike | Plane | None, timestamp_ns: int | None = None) -> None:
        """Give the tracker the latest screen pose (or plane) and the time of its frame.

        ``None`` or a refused pose is ignored (a frame without a screen does not erase the
        last pose: its age decides). Timestamps are Unix ns like the gaze samples' (default:
        now).
        """
        if not pose_usable(pose):
            return
        self.tracker.update(pose, time.time_ns() if timestamp_ns is None else int(timestamp_ns))

    @property
    def last_pose(self) -> tuple[PoseLike | Plane | None, int | None]:
        """(pose, timestamp_ns) of the tracker's latest pose."""
        return self.tracker.current

    def _tracked_ctx(self) -> tuple[PlaneContext | None, int | None]:
        """The tracker's pose, prepared (cached by identity), and its time."""
        pose, ts = self.tracker.current
        if pose is None:
            return None, None
        obj, ctx = self._tracked
        if obj is not pose:
            ctx = self._ctx(pose) if pose_usable(pose) else None
            self._tracked = (pose, ctx)
        return ctx, ts

    def _adhoc_ctx(self, pose: object) -> PlaneContext | None:
        obj, ctx = self._adhoc
        if obj is not pose:
            ctx = self._ctx(pose) if pose_usable(pose) else None  # type: ignore[arg-type]
            self._adhoc = (pose, ctx)
        return ctx

    def _select(self, pose: object, ts: int | None) -> tuple[PlaneContext | None, CorrectionStatus]:
        if pose is not None:
            ctx = self._adhoc_ctx(pose)
            if ctx is not None:
                return ctx, S.CORRECTED
            # a refused pose for this sample: as if none was given (tracked pose, fallback)
        cctx, cts = self._tracked_ctx()
        if cctx is not None and cts is not None:
            aged = self.pose_age.status((time.time_ns() if ts is None else ts) - cts)
            if aged is not None:
                return cctx, aged
        if self._fallback is not None:
            return self._fallback, S.FALLBACK_PLANE
        return None, S.NO_SCREEN

    # --- per sample ---------------------------------------------------------------------
    def _raw(self, x: float, y: float, status: CorrectionStatus, ts: int | None,
             angles: bool = True) -> CorrectionRecord:
        if angles:
            xn, yn = self.lens.undistort_one(x, y)
            return raw_record(x, y, status, ts, math.atan(xn), math.atan(yn))
        return raw_record(x, y, status, ts)

    def correct(self, x_px: float, y_px: float, pose: PoseLike | Plane | None = None,
                worn: bool = True, timestamp_ns: int | None = None) -> CorrectionRecord:
        """Correct one gaze sample; never raises on a bad sample (see statuses).

        Parameters
        ----------
        x_px, y_px : float
            Gaze pixel in the distorted scene image.
        pose : screen pose, Plane or None
            The plane for this sample; ``None`` uses the tracker's pose subject to its age,
            then the fallback.
        worn : bool
            The device's worn flag.
        timestamp_ns : int, optional
            The sample's Unix time (ns), to age the tracker's pose (default: now).
        """
        try:
            x = float(x_px)
            y = float(y_px)
        except (TypeError, ValueError):
            return raw_record(_NAN, _NAN, S.INVALID_GAZE, timestamp_ns)
        lens = self.lens   # LensTable.inside, inlined (NaN and ±inf compare False)
        inside = 0.0 <= x <= lens.x_max and 0.0 <= y <= lens.y_max
        if not worn:
            return self._raw(x, y, S.NOT_WORN, timestamp_ns, inside)
        if not inside:
            return self._raw(x, y, S.INVALID_GAZE, timestamp_ns, False)
        try:
            ctx, status = self._select(pose, timestamp_ns)
        except (TypeError, ValueError):  # not a pose at all: no screen for this sample
            ctx, status = None, S.NO_SCREEN
        if ctx is None:
            return self._raw(x, y, status, timestamp_ns)
        fast = self._fast
        if fast is None:
            fast = self._fast = self._make_fast()
        return fast(x, y, ctx, status, timestamp_ns)

    def _make_fast(self) -> Callable[[float, float, PlaneContext, CorrectionStatus, int | None],
                                     CorrectionRecord]:
        """The per-sample core as a closure over plain locals (attribute look-ups cost
        ~30 ns each; this path is ~5 µs beside the model call, so they matter)."""
        lens = self.lens
        pad, inv_step = LUT_PAD, 1.0 / LUT_STEP
        k1, k2, p1, p2, k3, k4, k5, k6 = lens.d
        fx, skew, cx, fy, cy = lens.k
        closed = lens.closed_form
        project = lens.project_one
        cornn = self._cornn
        # this corrector's own caller: its buffers, its lock (correctors sharing a model
        # do not wait on each other)
        run_one = cornn.one_runner() if isinstance(cornn, OnnxModel) else None
        rho = self._rho
        geom = self._geometry
        stage = self.stage
        tabs = self._wearer_tables() if geom is not None else {}
        # one node table: [x, y] of the lens, then the wearer's [dx, dy] and [A, B, C]
        has_dir = "dx" in tabs and "dy" in tabs
        has_cov = has_dir and all(n in tabs for n in ("A", "B", "C"))
        node = lens.nodes(*[tabs[n] for n in (("dx", "dy") if has_dir else ())
                            + (("A", "B", "C") if has_cov else ())])
        ex, ey, ez = geom.eye_mm if geom is not None else (0.0, 0.0, 0.0)
        nominal = stage == "physics+cornn"
        nex, ney, nez = geom.nominal_eye_mm if geom is not None else (0.0, 0.0, 0.0)
        bt, bp = geom.bias_rad if geom is not None else (0.0, 0.0)
        z0 = geom.z0_mm if geom is not None else 1.0
        nwz = z0 - nez
        learned = self._learned if stage == "physics+net" else None
        cond = self._conditioning() if learned is not None else ()
        # the wearer's conditioning is fixed for this profile: packed into the buffer once
        learned_one = learned.one_runner(cond) if isinstance(learned, OnnxModel) else None
        net = self.uses_net
        ra, rb = self._error.residual_ab
        rc = self._error.residual_c
        wlo, whi = self._error.w_measured
        base = self._error.covariance_baseline_deg2
        tlo, thi = W_RANGE
        # k(w): a quadratic (k₀, k₁, k₂), or knots (k1…k6 are the lens's)
        knots = is_knots(self._k)
        kws = [float(p[0]) for p in self._k] if knots else []  # type: ignore[index]
        kks = [float(p[1]) for p in self._k] if knots else []  # type: ignore[index]
        kslope = [(b - a) / (wb - wa) for a, b, wa, wb in zip(kks, kks[1:], kws, kws[1:])]
        nk = len(kws)
        ka, kb, kc = (0.0, 0.0, 0.0) if knots else cast("tuple[float, float, float]", self._k)
        klo, khi = K_W_RANGE
        c2 = radius_factor(self._error.coverage) ** 2
        raw = self._raw
        atan, tan, sqrt, atan2, finite = math.atan, math.tan, math.sqrt, math.atan2, math.isfinite
        record = CorrectionRecord
        off_plane, failed = S.OFF_PLANE, S.MODEL_FAILED

        def fast(x: float, y: float, ctx: PlaneContext, status: CorrectionStatus,
                 ts: int | None) -> CorrectionRecord:
            # bilinear look-up in the undistortion table (and the wearer's, same grid)
            gx = (x + pad) * inv_step
            gy = (y + pad) * inv_step
            i = int(gx)
            j = int(gy)
            a = gx - i
            b = gy - j
            i1, j1 = i + 1, j + 1
            w00, w01, w10, w11 = (1 - a) * (1 - b), a * (1 - b), (1 - a) * b, a * b
            r0, r1 = node[j], node[j1]
            p00, p01, p10, p11 = r0[i], r0[i1], r1[i], r1[i1]
            xn = p00[0] * w00 + p01[0] * w01 + p10[0] * w10 + p11[0] * w11
            yn = p00[1] * w00 + p01[1] * w01 + p10[1] * w10 + p11[1] * w11
            nx, ny, nz, nq = ctx.nx, ctx.ny, ctx.nz, ctx.nq
            # The ray (xn, yn, 1) meets the plane at s·(xn, yn, 1), s = n·q / n·r.
            den = nx * xn + ny * yn + nz
            if abs(den) < 1e-12 or nq / den <= 0:
                return raw(x, y, off_plane, ts)
            if has_dir:
                # the wearer's eye ray (tabulated direction) meets the plane at the target
                dx = p00[2] * w00 + p01[2] * w01 + p10[2] * w10 + p11[2] * w11
                dy = p00[3] * w00 + p01[3] * w01 + p10[3] * w10 + p11[3] * w11
                den = nx * dx + ny * dy + nz
                if abs(den) <= 1e-12:
                    return raw(x, y, off_plane, ts)
                s = (nq - nx * ex - ny * ey - nz * ez) / den
                if s <= 0:
                    return raw(x, y, off_plane, ts)
                tx, ty, tz = ex + s * dx, ey + s * dy, ez + s
                if nominal:   # as the nominal wearer would have reported it
                    vz = tz - nez
                    xg = (nex + nwz * tan(atan2(tx - nex, vz) + bt)) / z0
                    yg = (ney + nwz * tan(atan2(ty - ney, vz) + bp)) / z0
                else:
                    xg, yg = tx / tz, ty / tz
                den = nx * xg + ny * yg + nz
                if abs(den) < 1e-12 or nq / den <= 0:
                    return raw(x, y, off_plane, ts)
            else:
                xg, yg = xn, yn
            rt, rp = rho
            if not net:
                th, ph, tx, ty = atan(xg), atan(yg), xg, yg
            elif rt == 0.0 and rp == 0.0:  # tan(atan(x)) = x: skip two trig calls
                th, ph, tx, ty = atan(xg), atan(yg), xg, yg
            else:
                th, ph = atan(xg) + rt, atan(yg) + rp
                tx, ty = tan(th), tan(ph)
                den = nx * tx + ny * ty + nz
                if abs(den) < 1e-12 or nq / den <= 0:
                    return raw(x, y, off_plane, ts)
            ot, op, od = th, ph, _NAN
            if net or learned is not None:
                d = nq / den * sqrt(tx * tx + ty * ty + 1.0)
                try:
                    if learned_one is not None:
                        ot, op, od = learned_one(nx, ny, nz, th, ph, d, atan(xn), atan(yn))
                    elif learned is not None:
                        row = (nx, ny, nz, th, ph, d, atan(xn), atan(yn), *cond)
                        ot, op, od = np.asarray(learned(np.array([row], np.float32)),
                                                float)[0].tolist()
                    elif run_one is not None:
                        ot, op, od = run_one(nx, ny, nz, th, ph, d)
                    else:
                        ot, op, od = np.asarray(cornn(np.array([[nx, ny, nz, th, ph, d]],
                                                               np.float32)), float)[0].tolist()
                except Exception:  # a model failure must not stop the stream
                    return raw(x, y, failed, ts)
                if not (finite(ot) and finite(op)):   # NaN out: never "corrected" without values
                    return raw(x, y, failed, ts)
                tx, ty = tan(ot), tan(op)
            norm = sqrt(tx * tx + ty * ty + 1.0)
            den = nx * tx + ny * ty + nz
            if abs(den) > 1e-12 and nq / den > 0:
                s = nq / den
                dist = s * norm
            else:  # the corrected ray misses the plane: keep the model's own distance
                dist = float(od)
                s = dist / norm
            u = v = _NAN
            rot = ctx.rot
            if rot is not None:
                t = ctx.t
                qx, qy, qz = s * tx - t[0], s * ty - t[1], s - t[2]
                ru, rv, _ = rot
                u = ru[0] * qx + ru[1] * qy + ru[2] * qz
                v = rv[0] * qx + rv[1] * qy + rv[2] * qz
            if closed:  # distort_to_pixels inlined: a call costs ~0.1-0.3 µs per sample here
                r2 = tx * tx + ty * ty
                r4 = r2 * r2
                r6 = r4 * r2
                radial = (1 + k1 * r2 + k2 * r4 + k3 * r6) / (1 + k4 * r2 + k5 * r4 + k6 * r6)
                xy = tx * ty
                xd = tx * radial + 2 * p1 * xy + p2 * (r2 + 2 * tx * tx)
                yd = ty * radial + p1 * (r2 + 2 * ty * ty) + 2 * p2 * xy
                px, py = fx * xd + skew * yd + cx, fy * yd + cy
            else:
                px, py = project(tx, ty)
            if not (finite(px) and finite(py)):
                return raw(x, y, failed, ts)
            # the stated radius (module docstring; correction.uncertainty)
            w = 1000.0 / dist if dist > 0 else thi
            wc = wlo if w < wlo else whi if w > whi else w
            q2 = ra + (rb + rc * wc) * wc
            if q2 < 0.0:
                q2 = 0.0
            if has_cov:   # the fit's covariance beyond what q already holds
                wt = tlo if w < tlo else thi if w > thi else w
                va = p00[4] * w00 + p01[4] * w01 + p10[4] * w10 + p11[4] * w11
                vb = p00[5] * w00 + p01[5] * w01 + p10[5] * w10 + p11[5] * w11
                vc = p00[6] * w00 + p01[6] * w01 + p10[6] * w10 + p11[6] * w11
                extra = va + (vb + vc * wt) * wt - base
                if extra > 0.0:
                    q2 += c2 * extra
            psd = ctx.pose_sd_deg
            wk = klo if w < klo else khi if w > khi else w
            if knots:
                jk = bisect_left(kws, wk)
                kw = (kks[0] if jk == 0 else kks[-1] if jk >= nk
                      else kks[jk - 1] + kslope[jk - 1] * (wk - kws[jk - 1]))
            else:
                wk -= 1.0
                kw = ka + (kb + kc * wk) * wk
            if kw < 0.05:
                kw = 0.05
            return record(x, y, px, py, ot, op, dist, u, v, status,
                          sqrt(kw * kw * q2 + c2 * psd * psd), ts)

        return fast

    def _conditioning(self) -> tuple[float, ...]:
        """The wearer part of the learned stage's input (:func:`.learned.conditioning`)."""
        g = self._geometry
        assert g is not None
        trained = getattr(self._learned, "geometry", None)
        eye = trained.eye_mm if isinstance(trained, DeviceGeometry) else g.nominal_eye_mm
        return conditioning(g, eye)

    def _radius_batch(self, dist: FloatArray, wts: tuple, pose_sd: FloatArray) -> FloatArray:
        """The stated radius (deg) of corrected samples at distances ``dist`` (mm) with
        their table weights: the same sums as the per-sample path."""
        with np.errstate(divide="ignore"):
            w = np.where(dist > 0, 1000.0 / dist, W_RANGE[1])
        q2 = self._error.q2(w)
        c2 = radius_factor(self._error.coverage) ** 2
        tabs = self._wearer_tables() if self._geometry is not None else {}
        if "A" in tabs:   # the fit's covariance beyond what q already holds
            wt = np.clip(w, *W_RANGE)
            jsj = (self.lens.interp(tabs["A"], wts)
                   + (self.lens.interp(tabs["B"], wts) + self.lens.interp(tabs["C"], wts) * wt) * wt)
            q2 = q2 + c2 * np.maximum(jsj - self._error.covariance_baseline_deg2, 0.0)
        kw = k_at(self._k, w)
        return np.sqrt(kw * kw * q2 + c2 * np.asarray(pose_sd, dtype=np.float64) ** 2)

    # --- batch --------------------------------------------------------------------------
    def undistort_batch(self, px: npt.ArrayLike) -> FloatArray:
        """Pixels (N, 2) → normalised (N, 2) via the same table as the per-sample path."""
        return self.lens.undistort_batch(px)

    def _batch_planes(self, planes: BatchPlanes, n: int):
        """(normals, n·point, rotations, translations, has-plane, pose SD) per sample, and
        each sample's index into the distinct poses (or (1, …) arrays that broadcast when
        one plane serves all)."""
        if isinstance(planes, Plane) and np.ndim(planes.normal) == 2:
            pts = np.broadcast_to(np.asarray(planes.point, float), (n, 3))
            nrm = np.asarray(planes.normal, float)
            nrm = np.broadcast_to(nrm / np.linalg.norm(nrm, axis=-1, keepdims=True), (n, 3))
            has = np.all(np.isfinite(nrm), axis=1) & np.all(np.isfinite(pts), axis=1)
            return nrm, np.sum(nrm * pts, axis=-1), None, pts, has, np.zeros(n)
        if _is_per_sample(planes, n):
            uniq, index = self._distinct_ctx(cast(Sequence[PlaneSource | None], planes))
        else:
            uniq, index = [self._adhoc_ctx(planes)], np.zeros(n, np.intp)
        return self._stack_ctx(uniq, index)

    def _distinct_ctx(self, planes: Sequence[PlaneSource | None]
                      ) -> tuple[list[PlaneContext | None], npt.NDArray[np.intp]]:
        """One prepared plane per distinct pose object (None: unusable or absent) and each
        sample's index into them: poses repeat across samples (one per video frame)."""
        slot: dict[int, int] = {}
        uniq: list[PlaneContext | None] = []
        index = np.empty(len(planes), np.intp)
        for k, p in enumerate(planes):
            j = slot.get(id(p))
            if j is None:
                j = slot[id(p)] = len(uniq)
                uniq.append(self._ctx(p) if p is not None and pose_usable(p) else None)
            index[k] = j
        return uniq, index

    @staticmethod
    def _stack_ctx(uniq: list[PlaneContext | None], index: npt.NDArray[np.intp]):
        """Per-sample plane arrays from distinct contexts and each sample's index into them."""
        u = len(uniq)
        nrm = np.full((u, 3), np.nan)
        nq = np.full(u, np.nan)
        rot = np.full((u, 3, 3), np.nan)
        t = np.full((u, 3), np.nan)
        sd = np.full(u, np.nan)
        has = np.zeros(u, bool)
        for k, c in enumerate(uniq):
            if c is None:
                continue
            nrm[k], nq[k], t[k], sd[k], has[k] = (c.nx, c.ny, c.nz), c.nq, c.t, c.pose_sd_deg, True
            if c.rot is not None:
                rot[k] = np.array(c.rot).T
        if u == 1:
            # One plane for all samples (the usual case): keep (1, …) arrays, they broadcast.
            return nrm, nq, rot, t, np.broadcast_to(has, index.shape), sd
        return nrm[index], nq[index], rot[index], t[index], has[index], sd[index]

    def correct_batch(self, px: npt.ArrayLike, planes: BatchPlanes = None,
                      worn: npt.ArrayLike | None = None, timestamps_ns: npt.ArrayLike | None = None,
                      pose_timestamps_ns: npt.ArrayLike | None = None) -> np.ndarray:
        """Correct N samples at once (vectorised; one model call).

        Parameters
        ----------
        px : (N, 2) array
            Gaze pixels.
        planes : pose, Plane, Plane of (N, 3) arrays, sequence of N poses/planes/None, or None
            One plane for all, or one per sample (``None`` entries: no screen). ``None``
            uses the tracker's pose, then the fallback, like :meth:`correct` (aged against
            ``timestamps_ns``).
        worn : (N,) bool, optional
        timestamps_ns : (N,) int, optional
            Each sample's time.
        pose_timestamps_ns : (N,) int, optional
            With per-sample ``planes``: the time of each sample's pose frame. Each pose is
            then aged like the tracker's, by ``|timestamps_ns − pose_timestamps_ns|``:
            ``corrected`` within ``fresh_s``, ``stale_pose`` within ``max_age_s``, beyond
            that as if there were no pose (the fallback plane, else ``no_screen``). Without
            it, a given pose counts as fresh.

        Returns
        -------
        ndarray of :data:`~.records.RECORD_DTYPE`, shape (N,)
        """
        p = np.asarray(px, dtype=np.float64).reshape(-1, 2)
        n = p.shape[0]
        out = np.zeros(n, RECORD_DTYPE)
        ts = np.full(n, -1, np.int64) if timestamps_ns is None else \
            np.asarray(timestamps_ns, dtype=np.int64).reshape(n)
        out["raw_x"], out["raw_y"], out["x"], out["y"] = p[:, 0], p[:, 1], p[:, 0], p[:, 1]
        out["timestamp_ns"] = ts
        for f in ("theta", "phi", "distance_mm", "screen_u_mm", "screen_v_mm", "uncertainty_deg"):
            out[f] = np.nan
        if n == 0:
            return out
        status = np.empty(n, dtype="U14")
        no_pose = S.FALLBACK_PLANE if self._fallback is not None else S.NO_SCREEN
        if is_pose(planes) and not pose_usable(planes):
            planes = None  # one refused pose for all: as if none was given, like correct()
        if planes is None:
            # Age each sample against the tracker's pose (one pose: vectorised).
            tsa = np.where(ts < 0, time.time_ns(), ts)
            cctx, cts = self._tracked_ctx()
            if cctx is not None and cts is not None:
                fresh, stale = self.pose_age.classify(tsa - cts)
            else:
                fresh = stale = np.zeros(n, bool)
            nrm, nq, rot, t, has, sd = self._stack_ctx([cctx, self._fallback],
                                                       np.where(fresh | stale, 0, 1))
            status[:] = no_pose
        elif pose_timestamps_ns is not None:
            if not _is_per_sample(planes, n):
                raise ValueError("pose_timestamps_ns needs one pose (or None) per sample")
            pts_ns = np.asarray(pose_timestamps_ns, dtype=np.int64).reshape(n)
            uniq, index = self._distinct_ctx(cast(Sequence[PlaneSource | None], planes))
            usable = np.array([c is not None for c in uniq])[index]  # a refused pose: none
            fresh, stale = self.pose_age.classify(np.abs(ts - pts_ns), usable)
            # Too old or absent: the fallback plane (None without one), as for the tracker's.
            uniq.append(self._fallback)
            index = np.where(fresh | stale, index, len(uniq) - 1)
            nrm, nq, rot, t, has, sd = self._stack_ctx(uniq, index)
            status[:] = no_pose
        else:
            # Planes given with the samples: each is used as it is; no fallback.
            nrm, nq, rot, t, has, sd = self._batch_planes(planes, n)
            fresh, stale = np.broadcast_to(has, (n,)), np.zeros(n, bool)
            status[:] = S.NO_SCREEN
        status[fresh] = S.CORRECTED
        status[stale] = S.STALE_POSE
        wts = self.lens.weights_batch(p)
        xn_yn = np.stack([self.lens.interp(tab, wts) for tab in self.lens.flat], 1)
        raw_xy = xn_yn
        w1, h1 = self.camera.width - 1, self.camera.height - 1
        valid_px = (p[:, 0] >= 0) & (p[:, 0] <= w1) & (p[:, 1] >= 0) & (p[:, 1] <= h1)  # NaN: False
        raw_th, raw_ph = np.arctan(xn_yn[:, 0]), np.arctan(xn_yn[:, 1])
        out["theta"] = np.where(valid_px, raw_th, np.nan)
        out["phi"] = np.where(valid_px, raw_ph, np.nan)
        wmask = np.ones(n, bool) if worn is None else np.asarray(worn, bool).reshape(n)
        status[~valid_px] = S.INVALID_GAZE
        status[~wmask] = S.NOT_WORN
        todo = valid_px & wmask & has
        with np.errstate(invalid="ignore", divide="ignore"):
            den = nrm[:, 0] * xn_yn[:, 0] + nrm[:, 1] * xn_yn[:, 1] + nrm[:, 2]
            hit = (np.abs(den) >= 1e-12) & (nq / den > 0)
            geom = self._geometry
            if geom is not None:  # the wearer's eye ray (tabulated direction) on the plane
                tabs = self._wearer_tables()
                dxy = np.stack([self.lens.interp(tabs["dx"], wts),
                                self.lens.interp(tabs["dy"], wts)], 1)
                tg = intersect_eye_rays(dxy, np.broadcast_to(nrm, (n, 3)),
                                        np.broadcast_to(nq, (n,)), geom.eye_mm)
                if geom.stage == "physics+cornn":
                    xn_yn = reexpress_nominal(tg, geom)
                else:
                    xn_yn = tg[:, :2] / tg[:, 2:3]
                hit &= np.all(np.isfinite(xn_yn), axis=1)
                raw_th, raw_ph = np.arctan(xn_yn[:, 0]), np.arctan(xn_yn[:, 1])
                den = nrm[:, 0] * xn_yn[:, 0] + nrm[:, 1] * xn_yn[:, 1] + nrm[:, 2]
                hit &= (np.abs(den) >= 1e-12) & (nq / den > 0)
            if self._rho == (0.0, 0.0) or not self.uses_net:  # tan(atan(x)) = x
                th, ph, tx, ty = raw_th, raw_ph, xn_yn[:, 0], xn_yn[:, 1]
            else:
                th = raw_th + self._rho[0]
                ph = raw_ph + self._rho[1]
                tx, ty = np.tan(th), np.tan(ph)
                den = nrm[:, 0] * tx + nrm[:, 1] * ty + nrm[:, 2]
                hit &= (np.abs(den) >= 1e-12) & (nq / den > 0)
            off = todo & ~hit
            status[off] = S.OFF_PLANE
            todo &= hit
            d = nq / den * np.sqrt(tx * tx + ty * ty + 1.0)
        idx = np.flatnonzero(todo)
        if idx.size:
            every = idx.size == n
            sel = slice(None) if every else idx  # all valid (the usual case): no gathers

            def take(a):  # per-sample arrays are gathered; one-plane (1, …) arrays broadcast
                return a if a.shape[0] == 1 else a[sel]

            if self.uses_net:
                x6 = np.empty((idx.size, 6), np.float32)
                x6[:, :3] = take(nrm)
                x6[:, 3], x6[:, 4], x6[:, 5] = th[sel], ph[sel], d[sel]
                o = np.asarray(self._cornn(x6), dtype=np.float64)
                ot, op, od = o[:, 0], o[:, 1], o[:, 2]
                tx, ty = np.tan(ot), np.tan(op)
            elif self.stage == "physics+net" and self._learned is not None:
                # the learned stage: physics target, raw ray and the wearer's parameters
                x14 = np.empty((idx.size, mc.INPUT_WIDTHS[mc.KIND_WEARER]), np.float32)
                x14[:, :3] = take(nrm)
                x14[:, 3], x14[:, 4], x14[:, 5] = th[sel], ph[sel], d[sel]
                x14[:, 6] = np.arctan(raw_xy[sel, 0])
                x14[:, 7] = np.arctan(raw_xy[sel, 1])
                x14[:, 8:] = np.asarray(self._conditioning(), np.float32)
                o = np.asarray(self._learned(x14), dtype=np.float64)
                ot, op, od = o[:, 0], o[:, 1], o[:, 2]
                tx, ty = np.tan(ot), np.tan(op)
            else:  # physics stage: its ray is the corrected one
                ot, op, od = th[sel], ph[sel], d[sel]
                tx, ty = tx[sel], ty[sel]
            norm = np.sqrt(tx * tx + ty * ty + 1.0)
            nn, q = take(nrm), take(nq)
            with np.errstate(invalid="ignore", divide="ignore"):
                den = nn[:, 0] * tx + nn[:, 1] * ty + nn[:, 2]
                s = q / den
            miss = ~((np.abs(den) > 1e-12) & (s > 0))
            if miss.any():
                s = np.where(miss, od / norm, s)
            pix = self.lens.project_batch(tx, ty)
            # A row the model (or the projection) left non-finite is a failure, passed
            # through raw: a "corrected" status always carries finite values.
            failed = ~(np.isfinite(ot) & np.isfinite(op) & np.all(np.isfinite(pix), axis=1))
            raw_angles = (out["theta"][idx[failed]], out["phi"][idx[failed]]) \
                if failed.any() else None
            out["x"][sel], out["y"][sel] = pix[:, 0], pix[:, 1]
            out["theta"][sel], out["phi"][sel] = ot, op
            out["distance_mm"][sel] = s * norm
            if rot is not None:
                rel = np.stack([s * tx, s * ty, s], -1) - take(t)
                r = take(rot)
                # Rᵀ (p − t) for row vectors is (p − t) @ R
                uv = rel @ r[0] if r.shape[0] == 1 else np.einsum("nji,nj->ni", r, rel)
                out["screen_u_mm"][sel], out["screen_v_mm"][sel] = uv[:, 0], uv[:, 1]
            dist = s * norm
            k00, fa, fb, inside = wts
            sub = (k00[sel], fa[sel], fb[sel], inside[sel])
            out["uncertainty_deg"][sel] = self._radius_batch(dist, sub, take(sd))
            if raw_angles is not None:
                rows = idx[failed]
                status[rows] = S.MODEL_FAILED
                out["x"][rows], out["y"][rows] = p[rows, 0], p[rows, 1]
                out["theta"][rows], out["phi"][rows] = raw_angles
                for f in ("distance_mm", "screen_u_mm", "screen_v_mm", "uncertainty_deg"):
                    out[f][rows] = np.nan
        out["status"] = status
        return out


def card_error_model(model: object, kind: str) -> ErrorModel:
    """The error model a CorNN's card states: its evaluation's mean error per distance
    (``per_distance_mean_deg``) as mean squares (mean² · (1 + (SD/mean)²), the overall SD
    over mean), else one constant (``residual_sd_deg``: RMS); NaN when the card states
    nothing (a callable stand-in)."""
    card = getattr(model, "card", None)
    ev = card.get("evaluation") if isinstance(card, dict) else None
    ev = ev if isinstance(ev, dict) else {}
    src = {"residual": "the CorNN card's evaluation (its test cohort, not this wearer)"}
    per = ev.get("per_distance_mean_deg")
    mean, sd = ev.get("mean_error_deg"), ev.get("sd_deg")
    if isinstance(per, dict) and per and isinstance(mean, (int, float)) and mean > 0 \
            and isinstance(sd, (int, float)):
        cv2 = (float(sd) / float(mean)) ** 2
        groups = []
        for d, m in per.items():
            try:
                groups.append((float(d), float(m) ** 2 * (1.0 + cv2)))
            except (TypeError, ValueError):
                continue
        if groups:
            return ErrorModel.from_mean_squares(kind, groups, source=src)
    rms = model.residual_sd_deg() if isinstance(model, OnnxModel) else None
    return ErrorModel.constant(kind, _NAN if rms is None else float(rms) ** 2, source=src)
