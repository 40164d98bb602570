"""What the correction returns: a status per sample and the record of a corrected sample.

:class:`CorrectionStatus` names every outcome; :class:`CorrectionRecord` is one sample
(the per-sample path); :data:`RECORD_DTYPE` is the same record as a NumPy structured array
(the batch path), its ``status`` field holding the statuses' string values.
"""

from __future__ import annotations

from enum import Enum
from typing import NamedTuple

import numpy as np


class CorrectionStatus(str, Enum):
    """What happened to one gaze sample.

    A ``str`` enum: a status compares equal to its value (``status == "corrected"``), is
    written as its value (JSON, CSV, ``str()``, f-strings) and fits the batch records'
    ``status`` field.
    """

    #: Corrected with a pose younger than ``fresh_s`` (or given with the sample).
    CORRECTED = "corrected"
    #: Corrected with the last pose, older than ``fresh_s`` but within ``max_age_s``.
    STALE_POSE = "stale_pose"
    #: No usable pose: corrected with the configured fallback plane.
    FALLBACK_PLANE = "fallback_plane"
    #: No usable pose and no fallback: raw gaze passed through.
    NO_SCREEN = "no_screen"
    #: The glasses are not worn: raw gaze passed through.
    NOT_WORN = "not_worn"
    #: NaN or outside the image: raw values passed through.
    INVALID_GAZE = "invalid_gaze"
    #: The gaze ray misses the plane (parallel or behind): raw gaze passed through.
    OFF_PLANE = "off_plane"
    #: The drop-in could not set up correction (no model, unreadable calibration): raw.
    DISABLED = "disabled"
    #: The correction gave no finite result (the model's output was NaN or ±inf, or the
    #: model raised): raw gaze passed through, never a "corrected" row without values.
    MODEL_FAILED = "model_failed"

    def __str__(self) -> str:
        return self.value

    @property
    def corrected(self) -> bool:
        """Whether x, y went through the model."""
        return self in CORRECTED_STATUSES


#: Statuses whose x, y went through the model.
CORRECTED_STATUSES: frozenset[CorrectionStatus] = frozenset(
    {CorrectionStatus.CORRECTED, CorrectionStatus.STALE_POSE, CorrectionStatus.FALLBACK_PLANE})

#: Every status, in the order of :class:`CorrectionStatus`.
STATUSES: tuple[CorrectionStatus, ...] = tuple(CorrectionStatus)


class CorrectionRecord(NamedTuple):
    """One corrected gaze sample.

    Attributes
    ----------
    raw_x, raw_y : float
        The device's gaze pixel (distorted scene image).
    x, y : float
        Corrected gaze pixel (distorted image); the raw pixel when not corrected.
    theta, phi : float
        Corrected gaze angles (rad, camera frame, θ = atan2(x, z), φ = atan2(y, z)); for
        uncorrected samples, the raw ray's angles (NaN if the pixel is invalid).
    distance_mm : float
        Camera-to-gaze-point distance on the plane (NaN when not corrected).
    screen_u_mm, screen_v_mm : float
        Corrected gaze point in the screen frame (centre origin, u right, v down); NaN
        when the plane came without screen axes (a bare ``Plane``) or not corrected.
    status : CorrectionStatus
        What happened (see :class:`CorrectionStatus`).
    uncertainty_deg : float
        The stated uncertainty: a 2D angular radius (deg) holding the true target with a
        68 % probability (:mod:`.uncertainty`); NaN when not corrected.
    timestamp_ns : int or None
        The sample's timestamp, passed through.
    """

    raw_x: float
    raw_y: float
    x: float
    y: float
    theta: float
    phi: float
    distance_mm: float
    screen_u_mm: float
    screen_v_mm: float
    status: CorrectionStatus
    uncertainty_deg: float
    timestamp_ns: int | None


#: The structured dtype that :meth:`~.corrector.GazeCorrector.correct_batch` returns.
RECORD_DTYPE = np.dtype([
    ("raw_x", "f8"), ("raw_y", "f8"), ("x", "f8"), ("y", "f8"), ("theta", "f8"), ("phi", "f8"),
    ("distance_mm", "f8"), ("screen_u_mm", "f8"), ("screen_v_mm", "f8"), ("status", "U14"),
    ("uncertainty_deg", "f8"), ("timestamp_ns", "i8"),
])

_NAN = float("nan")


def raw_record(x: float, y: float, status: CorrectionStatus, timestamp_ns: int | None,
               theta: float = _NAN, phi: float = _NAN) -> CorrectionRecord:
    """A record that passes the raw pixel through with ``status`` (nothing corrected)."""
    return CorrectionRecord(x, y, x, y, theta, phi, _NAN, _NAN, _NAN, status, _NAN, timestamp_ns)
