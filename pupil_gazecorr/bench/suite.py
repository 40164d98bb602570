"""The plugin's speed, as ratios against references measured in the same run (``gazecorr bench``).

Measures, on this machine, single-threaded:

- ``correct_us_p50`` / ``correct_us_p99``: one :meth:`GazeCorrector.correct` call (cached
  pose, bundled CorNN), µs, on a gaze stream (fixations of 50 samples; ``per_sample_order``),
  with ``correct_random_*`` and ``learned_random_*`` on pixels in random order (the worst
  case: every sample reads its tables from far memory);
- ``onnx_us_p50`` / ``onnx_us_p99``: one bare onnxruntime ``session.run`` of the same model
  on one prepared (1, 6) float32 row, µs — the reference. The two are timed interleaved
  (sample by sample) so that machine load hits both alike;
- ``batch_per_s``: :meth:`GazeCorrector.correct_batch` throughput (samples/s) and
  ``onnx_batch_per_s``: bare onnxruntime on the same (N, 6) model inputs (best of repeats,
  interleaved, in thread CPU time so that other processes' load does not count);
- ``correct_us_p99_cpu``: the per-sample p99 in thread CPU time (wall-clock p99 on a shared
  machine mostly measures the scheduler);
- ``pose_ms_p50``: marker detection + pose (``screen.estimate_pose``) per 1088 × 1080 frame
  rendered by the simulator at 0.45–1.5 m and tilts up to 45°, OpenCV on one thread, with
  its reference (plain OpenCV detection, ``pose_bench_ref_detect_ms_p50``); the tracking
  path (``pose_track_*``), Neon frames (``pose_neon_*``) and frames/s per worker with 1 and
  2 processes (``pose_workers``) — the package's :mod:`pupil_gazecorr.bench.pose`, so an
  installed package and a checkout measure the same.

- ``geometry_*``: the same for a wearer with a fitted geometry (profile schema v2):
  ``geometry_us_p50`` stage ``physics`` (no net call), ``geometry_cornn_us_p50`` stage
  ``physics+cornn``, their ratios to ``onnx_us_p50`` and the batch throughputs.

- ``field_us_p50``: a wearer fitted as the wizard fits one (eye, gain, bias, error field,
  the error model of the stated uncertainty), stage ``physics``; ``learned_us_p50`` the
  same with the learned stage (``physics+net``) where the glasses have one, with
  ``learned_onnx_us_p50`` the learned net's own bare call.

Ratios and targets (docs/plugin.md, "Speed"): ``correct_over_onnx_p50`` ≤ 1.5,
``correct_us_p99`` ≤ 1000, ``batch_over_onnx`` ≥ 0.8, ``pose_ms_p50`` ≤ 5 (issue 21); the physics+cornn
stage: ``geometry_cornn_over_onnx_p50`` ≤ 1.5; the error field and the learned stage
(``field_over_onnx_p50``, ``learned_over_onnx_p50``, against bare onnxruntime of the bundled
CorNN) ≤ 1.3; the learned stage against its own net's bare call, timed interleaved with it
(``learned_over_own_onnx_p50``, the ratio that does not move with the host) ≤ 1.3.
"""

from __future__ import annotations

import math
import os
import platform
import time
from typing import Any

from ..core.device import DeviceSpec
from ..correction.corrector import ModelSource
from .correct import bench_correct
from .pose import bench_pose

TARGETS = {"correct_over_onnx_p50": ("<=", 1.5),
           "geometry_cornn_over_onnx_p50": ("<=", 1.5),
           "field_over_onnx_p50": ("<=", 1.3), "learned_over_onnx_p50": ("<=", 1.3),
           "learned_over_own_onnx_p50": ("<=", 1.3),
           "correct_us_p99": ("<=", 1000.0),
           "correct_us_p99_cpu": ("<=", 1000.0), "batch_over_onnx": (">=", 0.8),
           "pose_ms_p50": ("<=", 5.0), "pose_cpu_ms_p50": ("<=", 5.0)}


def run_bench(model: ModelSource = None, quick: bool = False, pose: bool = True, *,
              device: DeviceSpec) -> dict:
    """All measurements, the ratios, and whether each target is met (``device``: the
    glasses whose bundled CorNN and camera the correction is timed with)."""
    out: dict[str, Any] = {
        "machine": {"platform": platform.platform(), "processor": platform.processor(),
                    "cpu_count": os.cpu_count(), "python": platform.python_version(),
                    "load_avg_1m": os.getloadavg()[0] if hasattr(os, "getloadavg") else None},
        "when_unix_s": time.time(),
    }
    n = 1000 if quick else 5000
    out["device"] = device.name
    out.update(bench_correct(model, n_samples=n, batch=5000 if quick else 10000,
                             batch_repeats=3 if quick else 7, device=device))
    if pose:
        out.update(bench_pose(n_frames=32 if quick else 200))
    checks = {}
    for key, (op, limit) in TARGETS.items():
        v = out.get(key)
        if v is None or not math.isfinite(v):
            checks[key] = None
        else:
            checks[key] = bool(v <= limit) if op == "<=" else bool(v >= limit)
    out["targets"] = {k: f"{op} {lim}" for k, (op, lim) in TARGETS.items()}
    out["meets_target"] = checks
    return out
