"""``gazecorr bench``: the plugin's speed as ratios against references measured in the same
run — the correction against bare onnxruntime (:mod:`.correct`), marker detection and pose
against plain OpenCV (:mod:`.pose`), the whole suite and its targets (:mod:`.suite`)."""

from .correct import bench_correct
from .pose import bench_pose, run_pose_bench
from .suite import TARGETS, run_bench

__all__ = ["TARGETS", "bench_correct", "bench_pose", "run_bench", "run_pose_bench"]
