"""The correction: gaze pixel + screen plane + wearer profile → corrected gaze (DESIGN §4).

Modules in data-flow order: :mod:`.records` (statuses and records), :mod:`.planes` (the
plane of a sample), :mod:`.undistort` (pixels ↔ rays), :mod:`.corrector` (the pipeline),
:mod:`.geometry` and :mod:`.geometry_fit` (the wearer's eye, gain and bias: the physics
stage and its fit), :mod:`.profiles` (wearer profiles on disk), :mod:`.resolve` (camera,
profile, layout and model choice) and :mod:`.intrinsics_check`.
"""

from .corrector import GazeCorrector
from .geometry import WearerGeometry, nominal_geometry
from .intrinsics_check import IntrinsicsCheck, check_profile_intrinsics, warn_if_other_intrinsics
from .planes import PlaneContext, plane_context, plane_of
from .profiles import Profile, load_profile, save_profile
from .records import (
    CORRECTED_STATUSES,
    RECORD_DTYPE,
    STATUSES,
    CorrectionRecord,
    CorrectionStatus,
)

__all__ = [
    "CORRECTED_STATUSES", "RECORD_DTYPE", "STATUSES", "CorrectionRecord", "CorrectionStatus",
    "GazeCorrector", "IntrinsicsCheck", "PlaneContext", "Profile", "check_profile_intrinsics",
    "load_profile", "nominal_geometry", "plane_context", "plane_of", "save_profile",
    "warn_if_other_intrinsics", "WearerGeometry",
]
