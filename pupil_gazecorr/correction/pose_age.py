"""The pose-age policy: how old a screen pose may be for the sample it corrects.

The one place it lives. A pose whose frame is at most ``fresh_s`` from the sample corrects
it as ``corrected``; up to ``max_age_s`` as ``stale_pose``; beyond that the sample is
corrected as if there were no pose (the fallback plane, else ``no_screen``). The live paths
age the tracker's latest pose against each sample's time, offline correction each sample's
nearest frame (``|sample − frame|``); both ask this policy, per sample or vectorised.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import numpy.typing as npt

from ..core.validate import check_number
from .records import CorrectionStatus

S = CorrectionStatus

#: Generous bounds (s): a pose an hour old corrects nothing worth having.
MAX_AGE_LIMIT_S = 3600.0


@dataclass(frozen=True)
class PoseAgePolicy:
    """Pose ages that correct a sample as ``corrected`` (≤ ``fresh_s``) or ``stale_pose``
    (≤ ``max_age_s``); a ``fresh_s`` beyond ``max_age_s`` is ``max_age_s`` (no pose is
    fresh that is too old to use).

    Raises
    ------
    FormatError
        A limit that is not a finite number in [0, 3600] s.
    """

    fresh_s: float = 0.2
    max_age_s: float = 1.0

    def __post_init__(self) -> None:
        fresh = check_number(self.fresh_s, "fresh_s", 0.0, MAX_AGE_LIMIT_S)
        oldest = check_number(self.max_age_s, "max_age_s", 0.0, MAX_AGE_LIMIT_S)
        object.__setattr__(self, "fresh_s", min(fresh, oldest))
        object.__setattr__(self, "max_age_s", oldest)

    # cached: read for every gaze sample (status), and the fields never change (frozen)
    @cached_property
    def fresh_ns(self) -> int:
        return int(self.fresh_s * 1e9)

    @cached_property
    def max_age_ns(self) -> int:
        return int(self.max_age_s * 1e9)

    def status(self, age_ns: int) -> CorrectionStatus | None:
        """``corrected``, ``stale_pose``, or None (too old: as if there were no pose)."""
        if age_ns <= self.fresh_ns:
            return S.CORRECTED
        if age_ns <= self.max_age_ns:
            return S.STALE_POSE
        return None

    def classify(self, ages_ns: npt.ArrayLike, have: npt.ArrayLike | None = None
                 ) -> tuple[npt.NDArray[np.bool_], npt.NDArray[np.bool_]]:
        """(fresh, stale) masks of samples whose pose is ``ages_ns`` old (``have``: whether
        each sample has a pose at all; default all)."""
        ages = np.asarray(ages_ns, dtype=np.int64)
        has = np.ones(ages.shape, bool) if have is None else np.asarray(have, bool)
        fresh = has & (ages <= self.fresh_ns)
        stale = has & (ages > self.fresh_ns) & (ages <= self.max_age_ns)
        return fresh, stale

    def usable(self, ages_ns: npt.ArrayLike) -> npt.NDArray[np.bool_]:
        """Whether a pose this old corrects at all (``corrected`` or ``stale_pose``)."""
        return np.asarray(ages_ns, dtype=np.int64) <= self.max_age_ns
