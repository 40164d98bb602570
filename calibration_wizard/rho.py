"""ρ from the recorded calibration fixations, and the profile that stores it.

Thin glue over the plugin: :func:`pupil_gazecorr.core.offsets.rho_from_calnn` — CalNN
predicts, for each calibration target ṫᵢ on its plane nᵢ, the gaze ġ'ᵢ the *training*
wearer's device would have measured, and ġ' − γ becomes ρ with every distance weighted
equally (paper Eq. 6; MAD rejection of odd fixations per distance). Eq. 1–2
(``baseline_offset``) is computed beside it for comparison.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from pupil_gazecorr.core import offsets


def calnn_rho(calnn, normals: npt.ArrayLike, target_ang: npt.ArrayLike, gaze_ang: npt.ArrayLike,
              distance_mm: npt.ArrayLike) -> offsets.OffsetEstimate:
    """Eq. 6 ρ (radians) with its SD and bootstrap 95 % interval.

    ``distance_mm`` groups the fixations: pass each fixation's *planned* distance, so that
    Eq. 6 weights the distances the wearer sat at equally.
    """
    return offsets.rho_from_calnn(calnn, normals, target_ang, gaze_ang, distance_mm,
                                  robust="mad", n_boot=300)


def baseline_rho(target_ang: npt.ArrayLike, gaze_ang: npt.ArrayLike) -> np.ndarray:
    """Eq. 1–2 constant offset (radians), for comparison."""
    return offsets.baseline_offset(gaze_ang, target_ang)


def save_wearer_profile(path: Path | None, **info: Any) -> Path:
    """Save the wearer profile atomically in the plugin's format (:mod:`.profile_io`)."""
    from .profile_io import save

    return save(path, **info)
