"""The screen: its marker layout, the markers found in a frame, its pose, and the tracker
that keeps the latest trusted pose (in data-flow order: :mod:`.layout`, :mod:`.detect`,
:mod:`.pose`, :mod:`.tracker`)."""

from .detect import (
    CORNER_REFINEMENTS,
    DEFAULT_DETECTOR_PARAMETERS,
    Detections,
    detect_markers,
    detector_parameters,
    refine_corners_edges,
)
from .layout import CORNER_ROLES, LAYOUT_SCHEMA, MarkerLayout
from .pose import (
    CORNER_NOISE_FLOOR_PX,
    POSE_STATUSES,
    KnownPose,
    PoseLike,
    PoseQuality,
    ScreenPose,
    estimate_pose,
    points_from_screen_uv,
    pose_usable,
    screen_uv_from_points,
)
from .tracker import ScreenTracker

__all__ = [
    "CORNER_NOISE_FLOOR_PX", "CORNER_REFINEMENTS", "CORNER_ROLES", "DEFAULT_DETECTOR_PARAMETERS",
    "LAYOUT_SCHEMA", "POSE_STATUSES", "Detections", "KnownPose", "MarkerLayout", "PoseLike",
    "PoseQuality", "ScreenPose", "ScreenTracker", "detect_markers", "detector_parameters",
    "estimate_pose", "points_from_screen_uv", "pose_usable", "refine_corners_edges",
    "screen_uv_from_points",
]
