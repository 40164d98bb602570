"""Marker detection + screen pose per 1088 × 1080 frame, on one core, against a reference.

The benchmark itself is :func:`pupil_gazecorr.bench.pose.run_pose_bench` (in the package,
so that ``gazecorr bench`` measures the same thing installed or from a checkout); this is its
command line.

Run: ``python benchmarks/bench_pose.py [--n 200] [--threads 1] [--json OUT]``.
"""

from __future__ import annotations

import argparse
import json

from pupil_gazecorr.bench.pose import run_pose_bench
from pupil_gazecorr.core.atomic import atomic_write_text

__all__ = ["main", "run_pose_bench"]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=200, help="frames to time (default 200)")
    parser.add_argument("--threads", type=int, default=1, help="OpenCV threads (default 1)")
    parser.add_argument("--json", help="also write the result to this file")
    args = parser.parse_args(argv)
    result = run_pose_bench(args.n, args.threads)
    text = json.dumps(result, indent=2)
    print(text)
    if args.json:
        atomic_write_text(args.json, text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
