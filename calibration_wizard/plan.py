"""Which targets the wizard shows, where, and at which viewing distances.

Targets are in the screen frame (mm from the centre of the active area, u right, v down),
placed as fractions of the screen size so they stay clear of the corner markers. The
validation targets are different points from the calibration ones (a held-out check).
"""

from __future__ import annotations

import hashlib
import json
from typing import NamedTuple

CAL_FRACTIONS = tuple((fx, fy) for fy in (-0.3, 0.0, 0.3) for fx in (-0.3, 0.0, 0.3))
VAL_FRACTIONS = ((-0.15, -0.15), (0.15, -0.15), (-0.15, 0.15), (0.15, 0.15), (-0.4, 0.0), (0.4, 0.0))
#: The default plan (with 3 distances: 21 calibration + 9 validation = 30 fixations): the
#: corners, the middle of the left and right edges and the centre — eccentric targets
#: tell the gain from the eye position, three distances the eye from a bias.
GEOMETRY_CAL_FRACTIONS = ((-0.3, -0.3), (0.3, -0.3), (0.0, 0.0), (-0.3, 0.0), (0.3, 0.0),
                          (-0.3, 0.3), (0.3, 0.3))
GEOMETRY_VAL_FRACTIONS = ((-0.15, -0.15), (0.15, 0.15), (0.0, 0.25))
QUICK_CAL_FRACTIONS = ((0.0, 0.0), (-0.3, -0.3), (0.3, -0.3), (-0.3, 0.3), (0.3, 0.3))
QUICK_VAL_FRACTIONS = ((-0.15, 0.0), (0.15, 0.0), (0.0, -0.2), (0.0, 0.2))


class Target(NamedTuple):
    """One target of the plan.

    Attributes
    ----------
    key : unique id, ``"{phase}:d{distance index}:t{target index}"``.
    phase : ``"cal"`` or ``"val"``.
    distance_index, distance_mm : which viewing distance this target is recorded at.
    index : position within its phase and distance.
    u_mm, v_mm : planned position in the screen frame.
    """

    key: str
    phase: str
    distance_index: int
    distance_mm: float
    index: int
    u_mm: float
    v_mm: float


def make_plan(width_mm: float, height_mm: float, distances_mm: tuple[float, ...],
              cal_fractions=CAL_FRACTIONS, val_fractions=VAL_FRACTIONS) -> list[Target]:
    """The full sequence: calibration targets at every distance, then validation targets.

    ρ is computed between the two passes from the calibration points only; validation
    points never feed it.
    """
    if not distances_mm:
        raise ValueError("at least one viewing distance is needed")
    out: list[Target] = []
    for phase, fr in (("cal", cal_fractions), ("val", val_fractions)):
        for di, d in enumerate(distances_mm):
            for i, (fx, fy) in enumerate(fr):
                out.append(Target(f"{phase}:d{di}:t{i}", phase, di, float(d), i,
                                  round(fx * width_mm, 3), round(fy * height_mm, 3)))
    return out


def plan_key(plan: list[Target], screen_key: str) -> str:
    """A short hash that identifies a plan on a screen (a journal must match it to resume)."""
    blob = json.dumps([screen_key, [list(t) for t in plan]], sort_keys=True).encode()
    return hashlib.sha256(blob).hexdigest()[:16]
