"""Collection plans: a grid of screen poses in the camera frame, mapped to robot poses.

A grid config (JSON) gives the box in the scene-camera frame (mm), the spacing, the screen
orientations (yaw about the screen's v axis, pitch about its u axis, relative to facing the
camera squarely), the targets shown at each pose, the rig transforms, motion limits, the
payload and the keep-out zone around the wearer's head and the chin rest. :func:`make_plan`
turns it into waypoints in serpentine order; unreachable ones are listed, not silently
dropped. A plan file carries a SHA-256 of its content; :func:`load_plan` refuses an edited
or malformed plan with an error naming the file and the field.
"""

from __future__ import annotations

import copy
import hashlib
import json
from pathlib import Path

import numpy as np

from pupil_gazecorr.core.atomic import atomic_open, atomic_write_json, read_json
from pupil_gazecorr.core.errors import FormatError

from . import kinematics as kin

PLAN_SCHEMA = "gazecorr.collector.plan/1"
MAX_SPEED_M_S = 0.25          # conservative: a person sits in front of the robot
MAX_ACCELERATION_M_S2 = 1.2

# Robot base 0.95 m in front of the camera, 0.4 m below it and 0.4 m to its right, base z up
# (= camera −y), base y
# away from the wearer (= camera +z); the screen 80 mm in front of the flange, facing back.
DEFAULT_RIG = {
    "base_to_camera": {"rvec": kin.rvec_from_rotation(
                           [[1, 0, 0], [0, 0, -1], [0, 1, 0]]).tolist(),
                       "tvec_mm": [400.0, 400.0, 950.0]},
    "tcp_to_screen": {"rvec": [np.pi, 0.0, 0.0], "tvec_mm": [0.0, 0.0, 80.0]},
}

DEFAULT_CONFIG = {
    "box_mm": {"x": [-300.0, 300.0], "y": [-200.0, 200.0], "z": [500.0, 1300.0]},
    "spacing_mm": [150.0, 100.0, 200.0],
    "orientations_deg": [[0.0, 0.0], [25.0, 0.0], [-25.0, 0.0], [0.0, 25.0], [0.0, -25.0]],
    "targets_uv_mm": [[0.0, 0.0]],
    "screen_mm": [530.0, 300.0],
    "rig": DEFAULT_RIG,
    "motion": {"speed_m_s": 0.1, "acceleration_m_s2": 0.3, "settle_s": 0.5},
    "fixation": {"lead_s": 0.4, "duration_s": 0.6},
    "payload": {"mass_kg": 1.8, "cog_m": [0.0, 0.0, 0.04]},
    "keep_out": {"head_center_mm": [65.0, 30.0, -90.0], "head_radius_mm": 180.0,
                 "chin_rest_min_mm": [-60.0, 80.0, -200.0], "chin_rest_max_mm": [200.0, 420.0, 120.0],
                 "clearance_mm": 150.0},
    "workspace": {"base_z_min_m": 0.05, "reach_m": kin.UR5E_REACH_M,
                  "inner_radius_m": kin.UR5E_INNER_RADIUS_M},
}


def _err(where: str, msg: str) -> FormatError:
    return FormatError(f"{where}: {msg}")


def _numbers(d: dict, key: str, n: int | None, where: str) -> np.ndarray:
    if key not in d:
        raise _err(where, f"missing field '{key}'")
    try:
        a = np.asarray(d[key], dtype=np.float64)
    except (TypeError, ValueError):
        raise _err(where, f"field '{key}' must be numbers, got {d[key]!r}") from None
    if n is not None and a.shape != (n,):
        raise _err(where, f"field '{key}' must be {n} numbers, got {d[key]!r}")
    if not np.all(np.isfinite(a)):
        raise _err(where, f"field '{key}' has a non-finite value")
    return a


def validate_config(cfg: dict, where: str = "grid config") -> dict:
    """Merge ``cfg`` over the defaults and check every field; FormatError names the field."""
    out = copy.deepcopy(DEFAULT_CONFIG)
    unknown = set(cfg) - set(out)
    if unknown:
        raise _err(where, f"unknown field(s) {sorted(unknown)} (known: {sorted(out)})")
    for k, v in cfg.items():
        out[k] = {**out[k], **v} if isinstance(out[k], dict) and isinstance(v, dict) else v
    for axis in "xyz":
        lo, hi = _numbers(out["box_mm"], axis, 2, f"{where}: box_mm")
        if not lo <= hi:
            raise _err(f"{where}: box_mm.{axis}", f"min {lo} > max {hi}")
    if out["box_mm"]["z"][0] < 300:
        raise _err(f"{where}: box_mm.z", "screen nearer than 300 mm to the wearer's eye is refused")
    sp = _numbers(out, "spacing_mm", 3, where)
    if np.any(sp <= 0):
        raise _err(f"{where}: spacing_mm", "must be positive")
    ori = np.asarray(out["orientations_deg"], dtype=np.float64)
    if ori.ndim != 2 or ori.shape[1] != 2 or len(ori) == 0:
        raise _err(f"{where}: orientations_deg", "must be a list of [yaw, pitch] pairs")
    if np.any(np.abs(ori) > 60):
        raise _err(f"{where}: orientations_deg", "tilts beyond 60° hide the markers")
    tg = np.asarray(out["targets_uv_mm"], dtype=np.float64)
    if tg.ndim != 2 or tg.shape[1] != 2 or len(tg) == 0:
        raise _err(f"{where}: targets_uv_mm", "must be a list of [u, v] pairs")
    m = out["motion"]
    v = _numbers(m, "speed_m_s", None, f"{where}: motion")
    a = _numbers(m, "acceleration_m_s2", None, f"{where}: motion")
    if not 0 < v <= MAX_SPEED_M_S:
        raise _err(f"{where}: motion.speed_m_s", f"{float(v)} outside (0, {MAX_SPEED_M_S}] m/s")
    if not 0 < a <= MAX_ACCELERATION_M_S2:
        raise _err(f"{where}: motion.acceleration_m_s2",
                   f"{float(a)} outside (0, {MAX_ACCELERATION_M_S2}] m/s²")
    if _numbers(m, "settle_s", None, f"{where}: motion") < 0:
        raise _err(f"{where}: motion.settle_s", "must be ≥ 0")
    p = out["payload"]
    mass = _numbers(p, "mass_kg", None, f"{where}: payload")
    cog = _numbers(p, "cog_m", 3, f"{where}: payload")
    if not 0 <= mass <= kin.UR5E_MAX_PAYLOAD_KG:
        raise _err(f"{where}: payload.mass_kg", f"{float(mass)} outside [0, {kin.UR5E_MAX_PAYLOAD_KG}] kg")
    if np.linalg.norm(cog) > 0.3:
        raise _err(f"{where}: payload.cog_m", "centre of gravity more than 0.3 m from the flange")
    for key in ("base_to_camera", "tcp_to_screen"):
        if key not in out["rig"]:
            raise _err(f"{where}: rig", f"missing '{key}'")
        _numbers(out["rig"][key], "rvec", 3, f"{where}: rig.{key}")
        _numbers(out["rig"][key], "tvec_mm", 3, f"{where}: rig.{key}")
    _numbers(out, "screen_mm", 2, where)
    return out


def screen_rotation(center_mm: np.ndarray, yaw_deg: float, pitch_deg: float) -> np.ndarray:
    """Screen frame → camera rotation: facing the camera, then yawed and pitched."""
    z = center_mm / np.linalg.norm(center_mm)
    u = np.cross([0.0, 1.0, 0.0], z)
    u /= np.linalg.norm(u)
    v = np.cross(z, u)
    face = np.stack([u, v, z], axis=1)
    return face @ kin.rotation_from_rvec([0.0, np.radians(yaw_deg), 0.0]) \
        @ kin.rotation_from_rvec([np.radians(pitch_deg), 0.0, 0.0])


def serpentine(shape: tuple[int, int, int]) -> list[tuple[int, int, int]]:
    """Indices (ix, iy, iz) of a 3-D grid in boustrophedon order (z outer, x inner)."""
    nx, ny, nz = shape
    order = []
    flip_y = False
    for iz in range(nz):
        ys = range(ny - 1, -1, -1) if flip_y else range(ny)
        for k, iy in enumerate(ys):
            xs = range(nx - 1, -1, -1) if (k + iz * ny) % 2 else range(nx)
            order.extend((ix, iy, iz) for ix in xs)
        flip_y = not flip_y
    return order


def _screen_points(T_cam_screen: np.ndarray, size_mm) -> np.ndarray:
    w, h = size_mm[0] / 2, size_mm[1] / 2
    local = np.array([[0, 0, 0, 1], [-w, -h, 0, 1], [w, -h, 0, 1], [w, h, 0, 1], [-w, h, 0, 1]], float)
    return (T_cam_screen @ local.T).T[:, :3]


def keep_out_violation(points_mm: np.ndarray, keep_out: dict) -> str | None:
    """Why these camera-frame points are too close to the wearer, or None."""
    c = np.asarray(keep_out["head_center_mm"], float)
    r = float(keep_out["head_radius_mm"]) + float(keep_out["clearance_mm"])
    d = np.linalg.norm(points_mm - c, axis=-1)
    if np.any(d < r):
        return f"{float(d.min()):.0f} mm from the head centre (keep-out {r:.0f} mm)"
    lo = np.asarray(keep_out["chin_rest_min_mm"], float) - keep_out["clearance_mm"]
    hi = np.asarray(keep_out["chin_rest_max_mm"], float) + keep_out["clearance_mm"]
    if np.any(np.all((points_mm >= lo) & (points_mm <= hi), axis=-1)):
        return "inside the chin rest's keep-out box"
    return None


def _reach_problem(pose: np.ndarray, cfg: dict) -> str | None:
    ws = cfg["workspace"]
    T = kin.pose_to_matrix(pose)
    flange = T[:3, 3]  # the TCP is set to the flange on the robot; the screen offset is ours
    if not kin.reachable(flange, ws["reach_m"], ws["inner_radius_m"]):
        dist = np.linalg.norm(flange - [0, 0, kin.UR5E_SHOULDER_Z_M])
        return (f"flange at {np.round(flange, 3).tolist()} m is outside the UR5e workspace "
                f"({dist:.3f} m from the shoulder; reach {ws['reach_m']} m, column {ws['inner_radius_m']} m)")
    if flange[2] < ws["base_z_min_m"]:
        return f"flange {flange[2]:.3f} m above the base, below the table limit {ws['base_z_min_m']} m"
    return None


def make_plan(config: dict, where: str = "grid config") -> dict:
    """Plan from a grid config: waypoints (serpentine), unreachable points, estimate, hash."""
    cfg = validate_config(config, where)
    rig = kin.Rig.from_dict(cfg["rig"])
    box = cfg["box_mm"]
    axes = [np.arange(box[a][0], box[a][1] + 1e-9, s) if box[a][1] > box[a][0] else np.array([box[a][0]])
            for a, s in zip("xyz", cfg["spacing_mm"])]
    shape = tuple(len(a) for a in axes)
    waypoints, unreachable = [], []
    ori = [tuple(o) for o in cfg["orientations_deg"]]
    for k, (ix, iy, iz) in enumerate(serpentine(shape)):
        centre = np.array([axes[0][ix], axes[1][iy], axes[2][iz]])
        for yaw, pitch in (ori if k % 2 == 0 else ori[::-1]):
            T = kin.transform(screen_rotation(centre, yaw, pitch), centre)
            pose = rig.robot_pose_for(T)
            entry = {"grid_index": [ix, iy, iz], "center_mm": centre.tolist(),
                     "orientation_deg": [yaw, pitch]}
            why = keep_out_violation(_screen_points(T, cfg["screen_mm"]), cfg["keep_out"]) \
                or _reach_problem(pose, cfg)
            if why:
                unreachable.append({**entry, "reason": why})
                continue
            waypoints.append({"id": len(waypoints), **entry, "pose": pose.tolist(),
                              "screen_rvec": kin.rvec_from_rotation(T[:3, :3]).tolist(),
                              "screen_tvec_mm": centre.tolist(),
                              "targets_uv_mm": [list(map(float, t)) for t in cfg["targets_uv_mm"]]})
    plan = {"schema": PLAN_SCHEMA, "config": cfg, "grid_shape": list(shape),
            "waypoints": waypoints, "unreachable": unreachable}
    plan["path_problems"] = path_problems(plan)
    plan["estimate_s"] = estimate_duration(plan)
    plan["hash"] = plan_hash(plan)
    return plan


def path_problems(plan: dict) -> list[dict]:
    """Moves between consecutive waypoints that leave the workspace or enter the keep-out."""
    cfg = plan["config"]
    rig = kin.Rig.from_dict(cfg["rig"])
    problems = []
    wps = plan["waypoints"]
    for a, b in zip(wps, wps[1:]):
        for f in np.linspace(0, 1, 12)[1:-1]:
            pose = kin.interpolate_pose(a["pose"], b["pose"], f)
            why = _reach_problem(pose, cfg) or keep_out_violation(
                _screen_points(rig.screen_in_camera(pose), cfg["screen_mm"]), cfg["keep_out"])
            if why:
                problems.append({"from": a["id"], "to": b["id"], "reason": why})
                break
    return problems


def estimate_duration(plan: dict) -> float:
    """Seconds: every move (trapezoidal profile), settle time and fixations."""
    cfg = plan["config"]
    m, f = cfg["motion"], cfg["fixation"]
    poses = np.array([w["pose"] for w in plan["waypoints"]]).reshape(-1, 6)
    if len(poses) == 0:
        return 0.0
    d = np.linalg.norm(np.diff(poses[:, :3], axis=0), axis=1)
    rot = np.array([0.2 * kin.rotation_angle(a, b) for a, b in zip(poses, poses[1:])])
    length = np.maximum(d, rot) if len(d) else d
    moves = float(np.sum(kin.move_duration(length, m["speed_m_s"], m["acceleration_m_s2"])))
    n_fix = sum(len(w["targets_uv_mm"]) for w in plan["waypoints"])
    return moves + len(poses) * m["settle_s"] + n_fix * (f["lead_s"] + f["duration_s"])


def plan_hash(plan: dict) -> str:
    body = {k: v for k, v in plan.items() if k != "hash"}
    return hashlib.sha256(json.dumps(body, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def save_plan(plan: dict, path: str | Path) -> Path:
    if plan["path_problems"]:
        p = plan["path_problems"][0]
        raise FormatError(f"plan not written: the move from waypoint {p['from']} to {p['to']} "
                          f"is unsafe ({p['reason']}); change the box, spacing or rig")
    if not plan["waypoints"]:
        raise FormatError("plan not written: no reachable waypoint")
    atomic_write_json(path, plan)
    return Path(path)


def load_plan(path: str | Path) -> dict:
    """Read and check a plan file; FormatError names the file and what is wrong."""
    path = Path(path)
    plan = read_json(path, missing="cannot be read (No such file or directory)", object_only=False)
    if not isinstance(plan, dict) or plan.get("schema") != PLAN_SCHEMA:
        raise FormatError(f"{path}: not a collection plan (schema {PLAN_SCHEMA!r} expected)")
    for key in ("config", "waypoints", "hash"):
        if key not in plan:
            raise FormatError(f"{path}: missing field '{key}'")
    if plan_hash(plan) != plan["hash"]:
        raise FormatError(f"{path}: content does not match its hash (edited by hand?); "
                          "make a new plan with `gazecorr-train plan`")
    validate_config(plan["config"], f"{path}: config")
    seen = set()
    for i, w in enumerate(plan["waypoints"]):
        where = f"{path}: waypoints[{i}]"
        for key in ("id", "pose", "targets_uv_mm", "screen_rvec", "screen_tvec_mm"):
            if key not in w:
                raise FormatError(f"{where}: missing field '{key}'")
        _numbers(w, "pose", 6, where)
        if w["id"] in seen:
            raise FormatError(f"{where}: duplicate id {w['id']}")
        seen.add(w["id"])
        why = _reach_problem(np.asarray(w["pose"]), plan["config"])
        if why:
            raise FormatError(f"{where}: unreachable ({why})")
    if plan.get("path_problems"):
        raise FormatError(f"{path}: has unsafe moves: {plan['path_problems'][0]}")
    return plan


def describe(plan: dict) -> str:
    """The dry run's text: counts, time estimate and the unreachable points."""
    n = len(plan["waypoints"])
    n_fix = sum(len(w["targets_uv_mm"]) for w in plan["waypoints"])
    est = plan["estimate_s"]
    lines = [f"plan {plan['hash'][:12]}: grid {'×'.join(map(str, plan['grid_shape']))} × "
             f"{len(plan['config']['orientations_deg'])} orientations",
             f"  waypoints: {n} reachable, {len(plan['unreachable'])} unreachable; fixations: {n_fix}",
             f"  estimated time: {est / 60:.1f} min ({est / 3600:.2f} h)"]
    for u in plan["unreachable"]:
        lines.append(f"  unreachable: centre {np.round(u['center_mm']).tolist()} mm, "
                     f"orientation {u['orientation_deg']}°: {u['reason']}")
    for p in plan["path_problems"]:
        lines.append(f"  UNSAFE MOVE {p['from']} → {p['to']}: {p['reason']}")
    return "\n".join(lines)


def draw(plan: dict, path: str | Path) -> Path:
    """PNG of the grid in the camera frame: top and side views, order, unreachable points."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ok = np.array([w["center_mm"] for w in plan["waypoints"]]).reshape(-1, 3)
    bad = np.array([u["center_mm"] for u in plan["unreachable"]]).reshape(-1, 3)
    ko = plan["config"]["keep_out"]
    fig, axes = plt.subplots(1, 2, figsize=(11, 5))
    for ax, (i, j, name) in zip(axes, [(0, 2, "top view: x (right) vs z (forward)"),
                                       (2, 1, "side view: z (forward) vs y (down)")]):
        if len(ok):
            ax.plot(ok[:, i], ok[:, j], "-", color="0.7", lw=0.8, zorder=1)
            ax.scatter(ok[:, i], ok[:, j], c=np.arange(len(ok)), cmap="viridis", s=18, zorder=2,
                       label="waypoint (colour = order)")
        if len(bad):
            ax.scatter(bad[:, i], bad[:, j], marker="x", color="red", s=30, label="unreachable")
        c = ko["head_center_mm"]
        ax.add_patch(plt.Circle((c[i], c[j]), ko["head_radius_mm"] + ko["clearance_mm"], color="orange",
                                alpha=0.3, label="head keep-out"))
        ax.scatter([0], [0], marker="^", color="k", label="scene camera")
        ax.set_title(name)
        ax.set_aspect("equal")
        ax.set_xlabel("mm")
        if j == 1:
            ax.invert_yaxis()
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=4, fontsize=8)
    fig.suptitle(f"plan {plan['hash'][:12]}: {len(ok)} waypoints, {len(bad)} unreachable")
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    path = Path(path)
    try:
        with atomic_open(path, "wb") as fh:
            fig.savefig(fh, format="png", dpi=90)
    finally:
        plt.close(fig)
    return path
