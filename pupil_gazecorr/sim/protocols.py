"""The seed paper's protocols, simulated with the pinned forward model (docs/design.md#protocols).

* :func:`robot_grid` — training data: Wearer 0 in front of a UR5e that moves a screen
  through a box ≈ 1.5 m wide × 1.2 m high × 1.5 m deep, the screen tilted up to 45° from
  the line of sight, one target per fixation; 10,405 fixations.
* :func:`desk_grid` — test data: a fixed 24-inch screen facing the wearer, 10 columns × 8
  rows of targets at 50, 65, 80, 100 and 130 cm, 400 fixations per wearer.
* :func:`default_cohort` — the paper's 20 test wearers: 10 without correction (one of them,
  ``w10``, wears contact lenses and is noisier) and 10 with −2 D spectacles (gain ≈ 0.95).
* :func:`simulate_paper` — writes ``robot/`` and ``desk/`` dataset folders.

Each function returns ``(fixations, meta, truth)``: the table of
:data:`pupil_gazecorr.core.dataset.FIXATION_COLUMNS` (+ extras), the ``meta.json`` with the
*nominal* intrinsics, and the truth (true device and wearer parameters per wearer, the
effects) that only tests and evaluation read.

Modelling choices (docs/simulator.md says why):

* A fixation's gaze is the mean of its 200 Hz samples; it is drawn directly, with the
  wearer's ``noise_deg`` as the per-fixation RMS (sample noise averaged over ~160
  samples is negligible next to fixational instability, which dominates).
* ``distance_mm`` is the depth (camera-frame z) of the screen centre; for the desk grid
  that is exactly the protocol's nominal distance, and the screen plane is z = distance.
* Timestamps are realistic: a desk session lasts ≈ 12 min (the five distances in a
  random order per wearer, 30 s to move the screen between them), the robot grid is ten
  sessions of ≈ 27 min each, so the ``drift`` effect acts as it would.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np
import numpy.typing as npt
import pandas as pd
from tqdm import tqdm

from ..core.camera import CameraModel
from ..core.dataset import FIXATION_COLUMNS, write_dataset
from ..core.device import NOMINAL_EYE_MM, DeviceSpec, device_spec
from ..core.geometry import normalize
from .effects import TermCovariates, apply_effects, effect_terms
from .model import DeviceModel, Wearer, simulate_gaze_pixels, wearer_device

FloatArray = npt.NDArray[np.float64]
EffectValues = Mapping[str, Sequence[float] | float]

# --- desk grid (paper §4, test) ------------------------------------------------------------
DESK_DISTANCES_MM: tuple[float, ...] = (500.0, 650.0, 800.0, 1000.0, 1300.0)
DESK_COLUMNS, DESK_ROWS = 10, 8
#: Active area of the desk screen (a 24-inch 16:9 monitor), mm.
DESK_SCREEN_MM = (531.0, 299.0)
#: Spacing of the 10 × 8 target grid on that screen, mm (spans 450 × 266 mm).
DESK_SPACING_MM = (50.0, 38.0)
DESK_FIXATION_S = 1.5        # one target every 1.5 s (1 s fixation + saccade + jitter)
DESK_MOVE_S = 30.0           # moving the screen to the next distance
#: Recording orders of the desk grid (:func:`desk_schedule`).
DESK_ORDERS: tuple[str, ...] = ("random", "sequential", "sessions", "clock_restart")

# --- robot grid (paper §3, training) -------------------------------------------------------
ROBOT_N_FIXATIONS = 10_405
#: Box of screen centres in the camera frame (mm): 1.5 m wide, 1.2 m high, 1.5 m deep.
ROBOT_BOX_MM = ((-750.0 + NOMINAL_EYE_MM[0], 750.0 + NOMINAL_EYE_MM[0]),
                (-600.0 + NOMINAL_EYE_MM[1], 600.0 + NOMINAL_EYE_MM[1]),
                (500.0, 2000.0))
ROBOT_GRID_SHAPE = (11, 9, 11)       # x, y, z positions of the robot's grid
#: The robot's screen (a 15.6-inch monitor) active area, mm.
ROBOT_SCREEN_MM = (344.0, 194.0)
ROBOT_MAX_TILT_DEG = 45.0
ROBOT_MOVE_S = 4.0
ROBOT_FIXATION_S = 1.2
ROBOT_SESSIONS = 10

#: Start of the simulated recordings (2025-05-26 08:00 UTC), ns.
EPOCH_NS = 1_748_246_400_000_000_000
#: Margin (px) that gaze and target keep from the image border.
IMAGE_MARGIN_PX = 10.0


DEVICE_LABELS = {"invisible": "Pupil Invisible", "neon": "Neon"}


def desk_centre_xy_mm(device: str | DeviceSpec) -> tuple[float, float]:
    """The desk screen's centre in the camera frame, x and y (mm): straight ahead of the
    registry's cyclopean eye of that kind of glasses."""
    eye = device_spec(device).eye_mm
    return eye[0], eye[1]


def nominal_meta(protocol: str, camera: CameraModel, device: str, **extra) -> dict:
    """``meta.json`` of a simulated dataset: nominal intrinsics, device, protocol, provenance."""
    meta = {"camera": camera.to_dict(), "device": f"{DEVICE_LABELS.get(device, device)} (simulated)",
            "glasses": device,
            "protocol": protocol,
            "provenance": {"source": "simulated", "generator": "pupil_gazecorr.sim.protocols"}}
    meta.update(extra)
    return meta


def _truth(devices: Mapping[str, DeviceModel], wearers: Mapping[str, Wearer],
           effects: EffectValues | None, seed: int, protocol: str) -> dict:
    return {"protocol": protocol, "seed": seed,
            "effects": {k: np.atleast_1d(np.asarray(v, dtype=float)).tolist()
                        for k, v in (effects or {}).items()},
            "wearers": {wid: {"device": devices[wid].to_dict(), "wearer": wearers[wid].to_dict()}
                        for wid in wearers},
            "noise": "wearer.noise_deg is the RMS of the per-fixation gaze (mean of its samples)"}


def screen_axes(normals: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Screen u (right) and v (down) axes (N, 3) for screens with these normals.

    u is the camera's x axis projected onto the screen (a screen held level); the screen
    frame's z = u × v points into the screen, i.e. along −normal (docs/architecture.md).
    """
    n = normalize(normals)
    z = -n
    x = np.array([1.0, 0.0, 0.0])
    u = normalize(x - np.sum(x * z, axis=-1, keepdims=True) * z)
    v = np.cross(z, u)
    return u, v


def rotation_vectors(normals: npt.ArrayLike) -> FloatArray:
    """Rodrigues vectors (N, 3) of the screen poses whose axes :func:`screen_axes` gives."""
    import cv2

    u, v = screen_axes(normals)
    rot = np.stack([u, v, np.cross(u, v)], axis=-1)  # columns u, v, z
    return np.stack([cv2.Rodrigues(r)[0].ravel() for r in rot]) if len(rot) else np.zeros((0, 3))


def _table(wearer: str, session: str | npt.ArrayLike, timestamp_ns: npt.ArrayLike,
           px: FloatArray, targets: FloatArray, normals: FloatArray, uv: FloatArray,
           distance: FloatArray, **extra) -> pd.DataFrame:
    cols = {
        "wearer": wearer, "session": session, "timestamp_ns": np.asarray(timestamp_ns, np.int64),
        "gaze_x_px": px[:, 0], "gaze_y_px": px[:, 1],
        "target_x_mm": targets[:, 0], "target_y_mm": targets[:, 1], "target_z_mm": targets[:, 2],
        "normal_x": normals[:, 0], "normal_y": normals[:, 1], "normal_z": normals[:, 2],
        "screen_u_mm": uv[:, 0], "screen_v_mm": uv[:, 1], "distance_mm": distance,
    }
    df = pd.DataFrame(cols)
    assert tuple(df.columns) == FIXATION_COLUMNS
    for k, v in extra.items():
        df[k] = v
    return df


# --- cohort ------------------------------------------------------------------------------------
#: Parameters of the default cohort, calibrated to the paper's figures at the registry's
#: measured geometry (docs/simulator.md#calibration-to-the-paper; provenance in
#: COHORT_PROVENANCE).
COHORT_BIAS_SD_DEG = (1.4, 1.05)      # kappa residual, horizontal / vertical
COHORT_NOISE_DEG = 0.35               # per-fixation RMS
CONTACTS_NOISE_DEG = 0.8              # the contact-lens wearer (w10)
SPECTACLES_GAIN = (0.95, 0.01)        # −2 D spectacles: mean, SD over wearers
COHORT_FIELD_SD_DEG = 0.45            # SD of each smooth error-field coefficient
#: Wearer 0's kappa residual: fixed (not drawn) so the training-wearer offset that the
#: Baseline applies to everyone does not make the cohort's numbers hinge on one draw.
ROBOT_WEARER_BIAS_DEG = (-0.5, -0.3)
#: Wearer 0's noise and field size: the robot grid (the bundled models' training data,
#: whose SHA-256 their cards state) stays bit-identical whatever the test cohort becomes.
ROBOT_WEARER_NOISE_DEG = 0.35
ROBOT_WEARER_FIELD_SD_DEG = 0.45
#: Where each number of the default cohort comes from.
COHORT_PROVENANCE = {
    "eye_offset_mm": "each wearer's eye drawn from the glasses' measured spread between "
                     "wearers (core.device DeviceSpec.wearer_eye_sd_mm: the walking table's "
                     "quartiles, Niehorster et al., submitted; Invisible x 15.3, y 4.95 mm, "
                     "Neon x 1.87, y 9.52 mm), centred on the registry's eye",
    "bias_deg": "kappa residual, SD 1.4° horizontally, 1.05° vertically (exactly: the "
                "cohort's draws are standardised), calibrated with the measured eye spread "
                "to the seed paper's Baseline (Fig. 5: 2.5 ± 1.6°; Fig. 6a: a 2-3x fall "
                "from 50 to 130 cm) at the registry's geometry: the largest floor that keeps "
                "the fall at 2x (seeds 0-3: Baseline 2.08-2.32°, fall 2.01-2.11x; "
                "docs/simulator.md#calibration-to-the-paper)",
    "gain": "1 without spectacles; N(0.95, 0.01) for the 10 wearers with −2 D spectacles "
            "(the paper's cohort; Prentice's rule, 2 D at ≈ 27 mm from the eye's centre of "
            "rotation: ≈ 0.945)",
    "field_deg": "each coefficient N(0, 0.45°): per-target scatter ≈ 0.3° per component "
                 "at 50 cm after the wearer's mean is removed (the first calibration's; the "
                 "Baseline hardly depends on it: 0.45 → 0.9 moves it by 0.03°)",
    "noise_deg": "0.35° per fixation; 0.8° for the contact-lens wearer (w10)",
}


def _field(rng: np.random.Generator, sd: float) -> tuple[tuple[float, ...], tuple[float, ...]]:
    f = rng.normal(0.0, sd, size=(2, 5))
    return tuple(map(float, f[0])), tuple(map(float, f[1]))


def cohort_eye_offsets(seed: int, device: str | DeviceSpec, n: int = 20) -> FloatArray:
    """(n, 3) the default cohort's eye offsets for these glasses (mm): normal draws (their
    own stream, so the other draws do not depend on the glasses) made exactly zero-mean
    and of the glasses' measured spread between wearers (the cohort's mean eye is the
    registry's, its SD the measured one)."""
    z = np.random.default_rng([seed, 20, 1]).normal(0.0, 1.0, (n, 3))
    z = (z - z.mean(axis=0)) / z.std(axis=0, ddof=1)   # exactly the measured spread
    return z * np.asarray(device_spec(device).wearer_eye_sd_mm, dtype=np.float64)


def default_cohort(seed: int = 0, field_sd_deg: float = COHORT_FIELD_SD_DEG,
                   noise_deg: float = COHORT_NOISE_DEG, *,
                   device: str | DeviceSpec | None = None) -> list[Wearer]:
    """The paper's 20 test wearers.

    ``w01``–``w10`` wear no spectacles (``w10`` wears contact lenses: group ``"contacts"``,
    noise ``CONTACTS_NOISE_DEG``), ``w11``–``w20`` wear −2 D spectacles (gain ≈ 0.95).
    Each has a kappa-residual bias (exactly :data:`COHORT_BIAS_SD_DEG` across the cohort:
    1.4° horizontal, 1.05° vertical), a smooth
    error field over the visual field (the calibration-free gaze estimator's per-wearer
    error), coefficients N(0, ``field_sd_deg``), and — given the kind of glasses
    (``device``) — their own eye (``eye_offset_mm``, :func:`cohort_eye_offsets`): wearers'
    parallax differs as much as the glasses' measured spread says. Without ``device`` every
    eye sits at the glasses' (the draws are otherwise the same). Provenance:
    :data:`COHORT_PROVENANCE`.
    """
    rng = np.random.default_rng([seed, 20])
    eyes = (cohort_eye_offsets(seed, device) if device is not None else np.zeros((20, 3)))
    draws = []
    for i in range(20):
        z = (float(rng.normal()), float(rng.normal()))
        field = _field(rng, field_sd_deg)
        gain = float(rng.normal(*SPECTACLES_GAIN)) if i >= 10 else 1.0
        draws.append((z, field, gain))
    # the cohort's biases have exactly the stated spread (zero mean, the stated SD): which
    # wearer gets which bias is random, how much the cohort's wearers differ is not
    zb = np.asarray([d[0] for d in draws])
    zb = (zb - zb.mean(axis=0)) / zb.std(axis=0, ddof=1)
    bias = zb * np.asarray(COHORT_BIAS_SD_DEG)
    out = []
    for i, (_, field, gain) in enumerate(draws):
        wid = f"w{i + 1:02d}"
        b = (float(bias[i, 0]), float(bias[i, 1]))
        eye = tuple(float(v) for v in eyes[i])
        if i < 10:
            contacts = i == 9
            out.append(Wearer(wid, b, 1.0, (0.0, 0.0),
                              CONTACTS_NOISE_DEG if contacts else noise_deg, field,
                              "contacts" if contacts else "none", eye))
        else:
            out.append(Wearer(wid, b, gain, (0.0, 0.0), noise_deg, field, "spectacles", eye))
    return out


def robot_wearer(seed: int = 0) -> Wearer:
    """Wearer 0, who sat in front of the robot: no spectacles, a fixed modest bias, own field."""
    rng = np.random.default_rng([seed, 0])
    return Wearer("w00", ROBOT_WEARER_BIAS_DEG, 1.0, (0.0, 0.0), ROBOT_WEARER_NOISE_DEG,
                  _field(rng, ROBOT_WEARER_FIELD_SD_DEG), "robot")


def _terms(effects: EffectValues | None, uv: FloatArray, depth: FloatArray, t_s: FloatArray
           ) -> FloatArray | None:
    """What the term effects (screen, distance, time fields) add to the gaze, or None."""
    if not effects:
        return None
    extra = effect_terms(dict(effects), TermCovariates(uv, depth, t_s))
    return extra if np.any(extra) else None


# --- desk grid ---------------------------------------------------------------------------------
def desk_targets_uv() -> tuple[FloatArray, npt.NDArray[np.int64], npt.NDArray[np.int64]]:
    """The 80 screen positions (u, v) mm of the desk grid, with their column and row."""
    cols = np.arange(DESK_COLUMNS)
    rows = np.arange(DESK_ROWS)
    cc, rr = np.meshgrid(cols, rows)
    cc, rr = cc.ravel(), rr.ravel()
    u = (cc - (DESK_COLUMNS - 1) / 2) * DESK_SPACING_MM[0]
    v = (rr - (DESK_ROWS - 1) / 2) * DESK_SPACING_MM[1]
    return np.stack([u, v], -1), cc, rr


class DeskSchedule(NamedTuple):
    """When and where each desk-grid fixation of one wearer happens (:func:`desk_schedule`).

    Attributes
    ----------
    distance_idx : (N,) index into the protocol's distances.
    target_idx : (N,) index into :func:`desk_targets_uv` (row-major: ``row·columns + col``).
    session_idx : (N,) 0, 1, … (one per distance when the order records several sessions).
    t_s : (N,) seconds since the wearer put the glasses on, i.e. since their first
        fixation (what a drift acts on: the glasses stay on across back-to-back sessions).
    clock_s : (N,) the device clock in seconds (timestamps = start + clock): continuous
        across sessions, or restarting near zero at each session (``clock_restart``).
    """

    distance_idx: npt.NDArray[np.int64]
    target_idx: npt.NDArray[np.int64]
    session_idx: npt.NDArray[np.int64]
    t_s: FloatArray
    clock_s: FloatArray


def desk_schedule(order: str, rng: np.random.Generator, n_targets: int, n_distances: int
                  ) -> DeskSchedule:
    """The recording order of one wearer's desk grid.

    ``order`` is one of :data:`DESK_ORDERS`:

    * ``random`` — one session; the distances in a random order, the targets in a random
      order at each (the default; the paper's protocol);
    * ``sequential`` — one session; near to far, the targets row by row (raster), as one
      records by hand: time and distance go together;
    * ``sessions`` — near to far in raster order, one session (recording) per distance,
      back to back (1–3 min between: the recording stopped, the screen moved, a new one
      started; the glasses stay on) on one continuing device clock;
    * ``clock_restart`` — as ``sessions`` (the same fixations at the same times), but the
      device clock restarts near zero at each session (a phone reboot): timestamps of one
      wearer's sessions overlap.

    A drift acts over the time since the wearer's first fixation, across sessions.
    """
    if order not in DESK_ORDERS:
        raise ValueError(f"unknown desk-grid order {order!r}; known: {', '.join(DESK_ORDERS)}")
    if order == "random":
        # (the draw sequence of the original protocol: its datasets stay bit-identical)
        dist_order = rng.permutation(n_distances)
    else:
        dist_order = np.arange(n_distances)
    several = order in ("sessions", "clock_restart")
    d_idx, t_idx, s_idx, ts_all, clock = [], [], [], [], []
    t = 0.0
    session_start = 0.0
    for b, di in enumerate(dist_order):
        perm = rng.permutation(n_targets) if order == "random" else np.arange(n_targets)
        if b and several:
            t += float(rng.uniform(60.0, 180.0))   # a new recording, the glasses still on
            session_start = t
        elif b:
            t += DESK_MOVE_S
        ts = t + np.arange(n_targets) * DESK_FIXATION_S + rng.uniform(0.0, 0.3, n_targets)
        t = float(ts[-1]) + DESK_FIXATION_S
        d_idx.append(np.full(n_targets, di))
        t_idx.append(perm)
        s_idx.append(np.full(n_targets, b if several else 0))
        ts_all.append(ts - session_start)
        clock.append(ts)
    rel_s = np.concatenate(ts_all)          # since each session's start
    clock_s = np.concatenate(clock)         # the continuing clock
    sess = np.concatenate(s_idx).astype(np.int64)
    first = np.array([rel_s[sess == k].min() for k in range(sess.max() + 1)])
    rel_s = rel_s - first[sess]              # each session starts with its first fixation
    t_s = clock_s - clock_s.min()            # since the wearer's first fixation
    if several:
        # drawn for both orders, so that `sessions` and `clock_restart` give the same
        # fixations and differ only in the clock
        boot = rng.uniform(1.0, 30.0, sess.max() + 1)   # seconds since the clock restarted
    if order == "clock_restart":
        clock_s = rel_s + boot[sess]
    else:
        clock_s = t_s.copy()
    return DeskSchedule(np.concatenate(d_idx).astype(np.int64),
                        np.concatenate(t_idx).astype(np.int64), sess, t_s, clock_s)


def desk_grid(cohort: Sequence[Wearer] | None = None, seed: int = 0, *,
              device: DeviceModel, effects: EffectValues | None = None,
              progress: bool = False, order: str = "random",
              distances: Sequence[float] = DESK_DISTANCES_MM) -> tuple[pd.DataFrame, dict, dict]:
    """The desk grid for each wearer of ``cohort`` (default: :func:`default_cohort`).

    The screen (plane z = distance, normal (0, 0, −1), centred straight ahead of the
    device's registry eye, :func:`desk_centre_xy_mm`) at each of the five distances, the 80
    targets at each; 400 fixations per wearer, recorded in the ``order`` of
    :func:`desk_schedule` (default ``"random"``: one session, distances and targets in a
    random order). ``effects`` apply to every wearer
    (:func:`pupil_gazecorr.sim.effects.apply_effects`); a drift acts over the time since
    each session's start.

    Returns
    -------
    fixations, meta, truth
    """
    cohort = list(default_cohort(seed, device=device.name) if cohort is None else cohort)
    centre = desk_centre_xy_mm(device.name)
    rng = np.random.default_rng([seed, 1])
    uv, cc, rr = desk_targets_uv()
    n_t = len(uv)
    tables, devices, wearers = [], {}, {}
    for k, w0 in enumerate(tqdm(cohort, desc="desk grid", unit="wearer", disable=not progress)):
        # the wearer's own eye moved into their device: the truth states each wearer's
        # true device (what the oracle inverts)
        dev, w = wearer_device(*apply_effects(device, w0, effects))
        devices[w.wearer_id], wearers[w.wearer_id] = dev, w
        sch = desk_schedule(order, rng, n_t, len(distances))
        dist = np.asarray(distances, dtype=np.float64)[sch.distance_idx]
        idx, t_s = sch.target_idx, sch.t_s
        targets = np.stack([centre[0] + uv[idx, 0], centre[1] + uv[idx, 1],
                            dist], -1)
        normals = np.tile([0.0, 0.0, -1.0], (len(idx), 1))
        px = simulate_gaze_pixels(targets, t_s, dev, w, rng,
                                  extra_deg=_terms(effects, uv[idx], targets[:, 2], t_s))
        start_ns = EPOCH_NS + k * 3_600_000_000_000   # one wearer an hour
        if order == "clock_restart":   # each session's clock starts near zero
            start_ns = 0
        session = (np.char.add(f"desk-{w.wearer_id}-", (sch.session_idx + 1).astype(str))
                   if sch.session_idx.max() > 0 else f"desk-{w.wearer_id}")
        tables.append(_table(w.wearer_id, session,
                             start_ns + np.round(sch.clock_s * 1e9).astype(np.int64), px,
                             targets, normals,
                             uv[idx], dist, target_col=cc[idx], target_row=rr[idx],
                             group=w.group))
    fixations = pd.concat(tables, ignore_index=True)
    fixations.insert(len(FIXATION_COLUMNS), "fixation_id", np.arange(len(fixations)))
    meta = nominal_meta("desk-grid", device.camera, device.name, screen_mm=list(DESK_SCREEN_MM),
                        grid={"columns": DESK_COLUMNS, "rows": DESK_ROWS,
                              "spacing_mm": list(DESK_SPACING_MM),
                              "distances_mm": list(distances)}, order=order)
    return fixations, meta, _truth(devices, wearers, effects, seed, "desk-grid")


# --- robot grid --------------------------------------------------------------------------------
def _tilted(axis: FloatArray, max_deg: float, rng: np.random.Generator) -> FloatArray:
    """Unit vectors uniform on the cap of half-angle ``max_deg`` about each axis (N, 3)."""
    n = len(axis)
    cos_a = rng.uniform(np.cos(np.radians(max_deg)), 1.0, n)
    psi = rng.uniform(0.0, 2 * np.pi, n)
    sin_a = np.sqrt(1.0 - cos_a ** 2)
    helper = np.where(np.abs(axis[:, :1]) < 0.9, np.array([1.0, 0, 0]), np.array([0, 1.0, 0]))
    e1 = normalize(np.cross(axis, helper))
    e2 = np.cross(axis, e1)
    return (cos_a[:, None] * axis
            + sin_a[:, None] * (np.cos(psi)[:, None] * e1 + np.sin(psi)[:, None] * e2))


def robot_grid(seed: int = 0, n: int = ROBOT_N_FIXATIONS, wearer: Wearer | None = None, *,
               device: DeviceModel, effects: EffectValues | None = None,
               progress: bool = False) -> tuple[pd.DataFrame, dict, dict]:
    """The robot grid: Wearer 0 fixating targets on a screen the robot moves (``n`` fixations).

    The robot visits an 11 × 9 × 11 grid of screen centres in the box
    :data:`ROBOT_BOX_MM` (raster order, skipping centres the scene camera cannot see), with
    the screen's normal tilted up to 45° from the line of sight to the camera; at each pose
    the screen shows targets at random positions, one per fixation. Targets whose true
    position or gaze falls outside the image are redrawn, so exactly ``n`` fixations come.
    Extra columns: ``pose_id`` and the screen pose ``screen_rvec_*``, ``screen_tvec_*_mm``
    (screen frame → camera frame).
    """
    w0 = wearer or robot_wearer(seed)
    dev, w = wearer_device(*apply_effects(device, w0, effects))
    rng = np.random.default_rng([seed, 2])
    # one plan for all glasses: the paper's, for Pupil Invisible's field of view (a Neon
    # sees more of the box; planning for it would change the data its bundled pair learnt)
    nominal = CameraModel.invisible_default()
    axes = [np.linspace(lo, hi, k) for (lo, hi), k in zip(ROBOT_BOX_MM, ROBOT_GRID_SHAPE)]
    zz, yy, xx = np.meshgrid(axes[2], axes[1], axes[0], indexing="ij")
    centres = np.stack([xx.ravel(), yy.ravel(), zz.ravel()], -1)
    # The robot only visits poses whose whole screen the scene camera sees.
    half = np.hypot(*ROBOT_SCREEN_MM) / 2
    seen = np.ones(len(centres), bool)
    for dx in (-half, half):
        for dy in (-half, half):
            corner = centres + np.array([dx * 0.7, dy * 0.7, 0.0])
            seen &= nominal.in_image(nominal.points_to_pixels(corner), margin=-IMAGE_MARGIN_PX)
    centres = centres[seen]
    per_pose = int(np.ceil(n / len(centres)))
    normals = _tilted(normalize(-centres), ROBOT_MAX_TILT_DEG, rng)
    u_ax, v_ax = screen_axes(normals)
    # Draw candidate targets per pose; keep the first `per_pose` whose gaze lands in the image.
    m = per_pose * 4
    cand_uv = rng.uniform(-0.5, 0.5, (len(centres), m, 2)) * np.array(ROBOT_SCREEN_MM) * 0.9
    cand = (centres[:, None, :] + cand_uv[..., :1] * u_ax[:, None, :]
            + cand_uv[..., 1:] * v_ax[:, None, :])
    flat = cand.reshape(-1, 3)
    ideal_px = simulate_gaze_pixels(flat, np.zeros(len(flat)), dev, w, None, noise_deg=0.0)
    ok = (dev.camera.in_image(dev.camera.points_to_pixels(flat), margin=-IMAGE_MARGIN_PX)
          & dev.camera.in_image(ideal_px, margin=-IMAGE_MARGIN_PX)).reshape(len(centres), m)
    rank = np.cumsum(ok, axis=1)
    keep = ok & (rank <= per_pose)
    pose_id, slot = np.nonzero(keep)
    pose_id, slot = pose_id[:n], slot[:n]
    if len(pose_id) < n:
        raise RuntimeError(f"robot grid: only {len(pose_id)} of {n} targets are visible")
    targets = cand[pose_id, slot]
    uv = cand_uv[pose_id, slot]
    nrm = normals[pose_id]
    # Time: the robot moves, then the wearer fixates each target of the pose in turn.
    steps = np.where(np.r_[True, pose_id[1:] != pose_id[:-1]], ROBOT_MOVE_S, 0.0) + ROBOT_FIXATION_S
    t_abs = np.cumsum(steps + rng.uniform(-0.15, 0.15, n))
    session = np.minimum((np.arange(n) * ROBOT_SESSIONS) // n, ROBOT_SESSIONS - 1)
    sess_start = np.array([t_abs[session == s].min() for s in range(ROBOT_SESSIONS)])
    t_s = t_abs - sess_start[session]          # seconds since the session's start
    px = simulate_gaze_pixels(targets, t_s, dev, w, rng,
                              extra_deg=_terms(effects, uv, targets[:, 2], t_s))
    start_ns = EPOCH_NS + session.astype(np.int64) * 86_400_000_000_000   # a session a day
    rvec = rotation_vectors(normals)[pose_id]
    tvec = centres[pose_id]
    fixations = _table(w.wearer_id, np.char.add("robot-", np.char.zfill(
        (session + 1).astype(str), 2)), start_ns + np.round(t_s * 1e9).astype(np.int64), px,
        targets, nrm, uv, tvec[:, 2].copy(), fixation_id=np.arange(n), pose_id=pose_id,
        screen_rvec_x=rvec[:, 0], screen_rvec_y=rvec[:, 1], screen_rvec_z=rvec[:, 2],
        screen_tvec_x_mm=tvec[:, 0], screen_tvec_y_mm=tvec[:, 1], screen_tvec_z_mm=tvec[:, 2],
        group=w.group)
    if progress:
        tqdm.write(f"robot grid: {n} fixations, {len(np.unique(pose_id))} poses")
    meta = nominal_meta("robot-grid", device.camera, device.name, screen_mm=list(ROBOT_SCREEN_MM),
                        box_mm=[list(b) for b in ROBOT_BOX_MM], max_tilt_deg=ROBOT_MAX_TILT_DEG)
    return fixations, meta, _truth({w.wearer_id: dev}, {w.wearer_id: w}, effects, seed, "robot-grid")


# --- both, on disk -----------------------------------------------------------------------------
def simulate_paper(out_dir: str | Path, seed: int = 0, effects: EffectValues | None = None,
                   progress: bool = True, *, device: DeviceModel,
                   cohort: Sequence[Wearer] | None = None, order: str = "random"
                   ) -> dict[str, Path]:
    """Simulate the paper's experiment: ``out_dir/robot`` and ``out_dir/desk`` datasets.

    Returns ``{"robot": path, "desk": path}``. ``effects`` apply to both protocols;
    ``order`` is the desk grid's recording order (:func:`desk_schedule`).
    """
    out = Path(out_dir)
    robot = robot_grid(seed, effects=effects, device=device, progress=progress)
    desk = desk_grid(cohort, seed, effects=effects, device=device, progress=progress,
                     order=order)
    return {"robot": write_dataset(out / "robot", *robot[:2], truth=robot[2]),
            "desk": write_dataset(out / "desk", *desk[:2], truth=desk[2])}
