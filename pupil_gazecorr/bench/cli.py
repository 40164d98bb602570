"""``gazecorr bench``: measure correction and pose speed against references."""

from __future__ import annotations

import argparse

from ..core.atomic import atomic_write_json
from ..core.device import DEVICES, device_spec
from ..core.validate import check_output_file
from .suite import run_bench


def configure_parser(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", dest="json_out", help="write the results as JSON here")
    parser.add_argument("--model", help="CorNN .onnx (default: the bundled one)")
    parser.add_argument("--device", choices=sorted(DEVICES), default="invisible",
                        help="the glasses whose camera and bundled CorNN are timed (default "
                             "invisible)")
    parser.add_argument("--quick", action="store_true", help="fewer samples (a smoke run)")
    parser.add_argument("--no-pose", action="store_true", help="skip the marker/pose benchmark")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.json_out:                 # before a minute of timing, not after it
        check_output_file(args.json_out, "--json")
    res = run_bench(args.model, quick=args.quick, pose=not args.no_pose,
                    device=device_spec(getattr(args, "device", "invisible")))
    ok = res["meets_target"]

    def mark(key):
        return {True: "ok", False: "MISSED", None: "n/a"}[ok.get(key)]

    print(f"per sample: correct p50 {res['correct_us_p50']:.1f} µs, p99 {res['correct_us_p99']:.1f} µs; "
          f"bare onnxruntime p50 {res['onnx_us_p50']:.1f} µs → ratio "
          f"{res['correct_over_onnx_p50']:.2f} (≤ 1.5: {mark('correct_over_onnx_p50')}; "
          f"p99 ≤ 1 ms: {mark('correct_us_p99')})")
    print(f"per sample, pixels in random order (worst case): correct p50 "
          f"{res['correct_random_us_p50']:.1f} µs, ratio {res['correct_random_over_onnx_p50']:.2f}")
    print(f"per sample, a fitted wearer with an error field (no net): {res['field_us_p50']:.1f} µs, "
          f"ratio {res['field_over_onnx_p50']:.2f} (≤ 1.3: {mark('field_over_onnx_p50')})")
    if res.get("learned_us_p50") is not None:
        print(f"per sample, the learned stage: {res['learned_us_p50']:.1f} µs, ratio "
              f"{res['learned_over_onnx_p50']:.2f} to the bundled CorNN (≤ 1.3: "
              f"{mark('learned_over_onnx_p50')}), {res['learned_over_own_onnx_p50']:.2f} to its "
              f"own net (≤ 1.3: {mark('learned_over_own_onnx_p50')}); random order "
              f"{res['learned_random_over_own_onnx_p50']:.2f} to its own net")
    print(f"batch: {res['batch_per_s']:.0f}/s vs bare onnxruntime {res['onnx_batch_per_s']:.0f}/s → "
          f"ratio {res['batch_over_onnx']:.2f} (≥ 0.8: {mark('batch_over_onnx')})")
    if "pose_ms_p50" in res:
        ref = res["pose_bench_ref_detect_ms_p50"]
        print(f"pose: {res['pose_ms_p50']:.2f} ms p50 per frame wall (≤ 5: {mark('pose_ms_p50')}), "
              f"thread CPU {res['pose_cpu_ms_p50']:.2f} ms ({mark('pose_cpu_ms_p50')}); plain OpenCV "
              f"detection {ref:.2f} ms → ratio {res['pose_to_ref_ratio_p50']:.2f}; {res['pose_what']}")
        if "pose_track_ms_p50" in res:
            print(f"pose, tracking (live): {res['pose_track_ms_p50']:.2f} ms p50, ratio "
                  f"{res['pose_track_to_ref_ratio_p50']:.2f} to plain detection; Neon 1600x1200: "
                  f"{res['pose_neon_ms_p50']:.2f} ms, ratio {res['pose_neon_to_ref_ratio_p50']:.2f}")
        if "pose_workers" in res:
            w = res["pose_workers"]
            print(f"pose, frames/s per worker: 1 worker {w['1']:.0f}, 2 workers {w['2']:.0f} each "
                  f"→ speed-up {res['pose_workers_speedup']:.2f}x from 1 to 2")
    else:
        print("pose: not measured (--no-pose)")
    load = res["machine"].get("load_avg_1m")
    if load is not None:
        print(f"machine load average {load:.1f} on {res['machine']['cpu_count']} cores "
              f"(wall-clock numbers include other processes' load)")
    if args.json_out:
        atomic_write_json(args.json_out, res)
        print(f"wrote {args.json_out}")
    return 0
