"""Marker detection + screen pose per frame, on one core, against a reference (the pose benchmark).

The reference, measured in the same run on the same frames, interleaved frame by frame
(so machine load affects both alike): a plain ``cv2.cvtColor`` + ``ArucoDetector`` with
OpenCV's default parameters. The pose path adds the edge-fit corner refinement and the
pose fit with its quality. Rendering is timed too, against a full-frame ``cv2.remap``.

Frames are simulated (``pupil_gazecorr.sim.render``, default Invisible lens, 1088 × 1080,
default layout) at 0.45–1.5 m and tilts up to 45°; pose errors are reported on the same
frames.

It lives in the package so that ``gazecorr bench`` (:mod:`pupil_gazecorr.bench`) measures
the same thing installed or from a checkout; ``benchmarks/bench_pose.py`` is its command
line in the checkout.
"""

from __future__ import annotations

import os
import time

import cv2
import numpy as np

from ..core.camera import CameraModel
from ..core.geometry import rotation_from_rvec
from ..screen.layout import MarkerLayout
from ..screen.pose import estimate_pose
from ..sim.render import get_renderer, pose_looking_at

_POSES = [(d, tilt, roll) for d in (450, 700, 1000, 1500)
          for tilt, roll in (((0, 0), 0), ((30, 0), 15), ((0, 45), -20), ((-25, 25), 30))]


def _frames(camera: CameraModel, layout: MarkerLayout):
    renderer = get_renderer(camera, layout)
    out = []
    for d, tilt, roll in _POSES:
        rvec, tvec = pose_looking_at(d, tilt, roll)
        out.append((renderer.render(rvec, tvec, target_uv_mm=(30.0, -20.0)), rvec, tvec, d))
    return renderer, out


def _pct(values, q) -> float:
    return float(np.percentile(np.asarray(values) * 1e3, q))


def run_pose_bench(n: int = 200, threads: int = 1) -> dict:
    """Time detection + pose (and rendering) on ``n`` simulated frames.

    Parameters
    ----------
    n : frames to time, cycling through the 16 poses (the first 16 also give the errors).
    threads : OpenCV threads during the run (restored afterwards).

    Returns
    -------
    dict
        JSON-ready: ``pose_ms_p50``, ``pose_ms_p99``, ``ref_detect_ms_p50``,
        ``ref_detect_ms_p99``, ``pose_to_ref_ratio_p50``, ``pose_cpu_ms_p50``,
        ``ref_detect_cpu_ms_p50`` (thread CPU time), ``render_ms_p50``, ``render_ms_p99``,
        ``ref_remap_ms_p50``, ``render_to_remap_ratio_p50``, ``pos_err_pct_max``,
        ``normal_err_deg_max``, ``n_frames``, ``n_poses``, ``threads``, ``load_avg_1min``
        and ``data``.
    """
    camera = CameraModel.invisible_default()
    layout = MarkerLayout.default()
    old_threads = cv2.getNumThreads()
    cv2.setNumThreads(int(threads))
    try:
        renderer, frames = _frames(camera, layout)
        plain = cv2.aruco.ArucoDetector(layout.aruco_dictionary, cv2.aruco.DetectorParameters())
        ident_x, ident_y = np.meshgrid(np.arange(camera.width, dtype=np.float32),
                                       np.arange(camera.height, dtype=np.float32))
        # Warm-up: caches (detectors, textures, maps) are filled outside the timed loop.
        for img, *_ in frames[:4]:
            estimate_pose(img, camera, layout, timestamp_ns=0)
            plain.detectMarkers(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY))
        t_pose, t_ref, t_render, t_remap = [], [], [], []
        c_pose, c_ref = [], []  # this thread's CPU time: less inflated by a busy machine
        pos_err, ang_err = [], []
        for i in range(int(n)):
            img, rvec, tvec, d = frames[i % len(frames)]
            c0, t0 = time.thread_time(), time.perf_counter()
            plain.detectMarkers(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY))
            c1, t1 = time.thread_time(), time.perf_counter()
            pose = estimate_pose(img, camera, layout, timestamp_ns=i)
            c2, t2 = time.thread_time(), time.perf_counter()
            c_ref.append(c1 - c0)
            c_pose.append(c2 - c1)
            renderer.render(rvec, tvec, target_uv_mm=(30.0, -20.0))
            t3 = time.perf_counter()
            cv2.remap(img, ident_x, ident_y, cv2.INTER_LINEAR)
            t4 = time.perf_counter()
            t_ref.append(t1 - t0)
            t_pose.append(t2 - t1)
            t_render.append(t3 - t2)
            t_remap.append(t4 - t3)
            if i < len(frames):
                if pose is None or not pose.ok:
                    pos_err.append(np.inf)
                    ang_err.append(np.inf)
                    continue
                n_true = rotation_from_rvec(rvec)[:, 2]
                pos_err.append(100 * np.linalg.norm(pose.tvec - tvec) / d)
                ang_err.append(np.degrees(np.arccos(np.clip(n_true @ pose.rotation[:, 2], -1, 1))))
    finally:
        cv2.setNumThreads(old_threads)
    return {
        "pose_ms_p50": _pct(t_pose, 50), "pose_ms_p99": _pct(t_pose, 99),
        "ref_detect_ms_p50": _pct(t_ref, 50), "ref_detect_ms_p99": _pct(t_ref, 99),
        "pose_to_ref_ratio_p50": float(np.median(t_pose) / np.median(t_ref)),
        "pose_cpu_ms_p50": _pct(c_pose, 50), "ref_detect_cpu_ms_p50": _pct(c_ref, 50),
        "render_ms_p50": _pct(t_render, 50), "render_ms_p99": _pct(t_render, 99),
        "ref_remap_ms_p50": _pct(t_remap, 50),
        "render_to_remap_ratio_p50": float(np.median(t_render) / np.median(t_remap)),
        "pos_err_pct_max": float(np.max(pos_err)), "normal_err_deg_max": float(np.max(ang_err)),
        "n_frames": int(n), "n_poses": len(frames), "threads": int(threads),
        "load_avg_1min": float(os.getloadavg()[0]) if hasattr(os, "getloadavg") else None,
        "data": "simulated frames (sim.render, Invisible default lens, 0.45-1.5 m, tilts to 45 deg)",
    }


def bench_pose(n_frames: int = 200) -> dict:
    """The package's pose benchmark (:func:`run_pose_bench`), one
    OpenCV thread, its keys as ``gazecorr bench`` reports them.

    Keys that :func:`run_pose_bench` already names ``pose_*`` are
    kept; the others get a ``pose_bench_`` prefix (``pose_bench_ref_detect_ms_p50``, ...).
    """
    res = run_pose_bench(n=n_frames, threads=1)
    res = {(k if k.startswith("pose_") else f"pose_bench_{k}"): v for k, v in res.items()}
    res["pose_what"] = (f"pupil_gazecorr.bench.pose.run_pose_bench, {res['pose_bench_n_frames']} "
                        f"frames, cv2 threads 1 ({res['pose_bench_data']})")
    return res
