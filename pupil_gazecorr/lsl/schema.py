"""The LSL streams ``gazecorr lsl-relay`` publishes: Pupil Labs' ``lsl-relay`` schema, plus
the correction.

Pupil Labs' relay (``pupil-labs/lsl-relay`` 3.2.3, ``outlets.py`` and ``channels.py``)
publishes, per device:

- ``{prefix}_Gaze``: type ``Gaze``, ``cf_double64``, irregular rate, ``source_id``
  ``{device_id}_Gaze``, channels ``x``, ``y`` (``eye`` both, ``metatype`` ScreenX /
  ScreenY, ``unit`` pixels, ``coordinate_system`` world);
- ``{prefix}_Event``: type ``Event``, ``cf_string``, ``source_id`` ``{device_id}_Event``,
  one channel ``Event`` (``format`` string);
- both with ``desc/acquisition``: ``manufacturer`` "Pupil Labs", ``model`` ("Pupil
  Invisible", "Neon", "Unknown"), ``serial_number``, ``lsl_relay_version``,
  ``session_id``, ``clock_offset_ns``.

The prefix defaults to ``pupil_labs``, as there, so a LabRecorder set-up or an analysis
that looks for ``pupil_labs_Gaze`` finds the corrected stream unchanged. ``x``, ``y`` are
the *corrected* gaze pixels; :data:`EXTRA_GAZE_CHANNELS` follow them: the sample's
correction status (its index in :data:`~pupil_gazecorr.correction.records.STATUSES`, the
codes listed in the channel's ``codes``), the raw pixels, the distance, the point on the
screen in mm and the uncertainty — one correction record per sample. The acquisition block
also holds ``gaze_correction``: what the correction was assembled from.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from ..correction.records import STATUSES, CorrectionRecord

#: The two channels of Pupil Labs' relay, in its order: (label, its description).
RELAY_GAZE_CHANNELS: tuple[tuple[str, dict[str, str]], ...] = tuple(
    ("xy"[i], {"label": "xy"[i], "eye": "both", "metatype": "Screen" + "XY"[i],
               "unit": "pixels", "coordinate_system": "world"}) for i in range(2))

#: What follows them: one correction record per sample.
EXTRA_GAZE_CHANNELS: tuple[tuple[str, dict[str, str]], ...] = (
    ("correction_status", {"label": "correction_status", "metatype": "CorrectionStatus",
                           "unit": "code"}),
    ("raw_x", {"label": "raw_x", "eye": "both", "metatype": "ScreenX", "unit": "pixels",
               "coordinate_system": "world", "note": "as the device sent it"}),
    ("raw_y", {"label": "raw_y", "eye": "both", "metatype": "ScreenY", "unit": "pixels",
               "coordinate_system": "world", "note": "as the device sent it"}),
    ("distance_mm", {"label": "distance_mm", "unit": "millimeters",
                     "coordinate_system": "scene camera", "note": "camera to gaze point"}),
    ("screen_u_mm", {"label": "screen_u_mm", "unit": "millimeters", "coordinate_system": "screen",
                     "note": "from the screen centre, right"}),
    ("screen_v_mm", {"label": "screen_v_mm", "unit": "millimeters", "coordinate_system": "screen",
                     "note": "from the screen centre, down"}),
    ("uncertainty_deg", {"label": "uncertainty_deg", "unit": "degrees",
                         "note": "2D radius holding the true target with 68 % probability "
                                 "(docs/plugin.md#uncertainty)"}),
)

GAZE_CHANNELS = RELAY_GAZE_CHANNELS + EXTRA_GAZE_CHANNELS
EVENT_CHANNELS: tuple[tuple[str, dict[str, str]], ...] = (
    ("Event", {"label": "Event", "format": "string"}),)

#: A status's code on the ``correction_status`` channel.
STATUS_CODE: dict[str, int] = {str(s): i for i, s in enumerate(STATUSES)}


def gaze_values(rec: CorrectionRecord) -> list[float]:
    """One sample of the gaze outlet, in :data:`GAZE_CHANNELS` order."""
    return [rec.x, rec.y, float(STATUS_CODE[str(rec.status)]), rec.raw_x, rec.raw_y,
            rec.distance_mm, rec.screen_u_mm, rec.screen_v_mm, rec.uncertainty_deg]


def model_name(hardware_version: str | None) -> str:
    """The relay's ``model``: "Pupil Invisible" (hardware 1), "Neon" (2), else "Unknown"."""
    major = str(hardware_version or "").strip().split(".")[0]
    return {"1": "Pupil Invisible", "2": "Neon"}.get(major, "Unknown")


def serial_number(hardware: Any) -> str:
    """The relay's ``serial_number``, as it picks it: the module's serial if the status has
    one, else the scene camera's, else "default"."""
    module = getattr(hardware, "module_serial", None)
    if module:
        return str(module)
    return str(getattr(hardware, "world_camera_serial", None) or "default")


def acquisition(*, model: str, serial: str, version: str, session_id: str,
                clock_offset_ns: int) -> dict[str, str]:
    """The relay's ``desc/acquisition`` entries, in its order."""
    return {"manufacturer": "Pupil Labs", "model": model, "serial_number": serial,
            "lsl_relay_version": version, "session_id": session_id,
            "clock_offset_ns": str(int(clock_offset_ns))}


def stream_info(lsl: Any, *, prefix: str, kind: str, channel_format: int, device_id: str,
                channels: Iterable[tuple[str, dict[str, str]]], acquisition_info: dict[str, str],
                correction: dict[str, str] | None = None) -> Any:
    """A ``pylsl.StreamInfo`` as the relay makes it (``lsl`` is the ``pylsl`` module)."""
    chans = list(channels)
    info = lsl.StreamInfo(name=f"{prefix}_{kind}", type=kind, channel_count=len(chans),
                          channel_format=channel_format, source_id=f"{device_id}_{kind}")
    acq = info.desc().append_child("acquisition")
    for key, value in acquisition_info.items():
        acq.append_child_value(key, value)
    if correction is not None:
        corr = acq.append_child("gaze_correction")
        for key, value in correction.items():
            corr.append_child_value(key, value)
    xml_channels = info.desc().append_child("channels")
    for _, entries in chans:
        chan = xml_channels.append_child("channel")
        for key, value in entries.items():
            chan.append_child_value(key, value)
        if entries["label"] == "correction_status":
            codes = chan.append_child("codes")
            for name, code in STATUS_CODE.items():
                codes.append_child_value(name, str(code))
    return info
