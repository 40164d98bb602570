"""Choosing what a correction runs with: the camera, the wearer profile, the marker layout
and the CorNN, from an argument, else the environment, else the default.

The one place these choices are made, for the drop-in (:mod:`pupil_gazecorr.simple`) and
offline correction (:mod:`pupil_gazecorr.cloud`) alike:

- profile: the argument (a :class:`~.profiles.Profile`, a name or a path), else
  ``$GAZECORR_PROFILE``, else none (ρ = 0);
- layout: the argument (a :class:`~pupil_gazecorr.screen.layout.MarkerLayout` or a layout
  JSON path), else ``$GAZECORR_LAYOUT``, else ``MarkerLayout.default()``;
- CorNN: the argument, else ``$GAZECORR_CORNN``, else the bundled model *of the connected
  device* (``models/assets`` for Pupil Invisible, ``models/assets/neon`` for Neon): a device
  without bundled models gets a ``ModelError`` (the caller reports it as a status), never
  another device's models; ``device_name`` names the device from the realtime API's
  hardware version or a Cloud export's ``info.json``;
- camera: the argument (a ``scene_camera.json`` path or a ``CameraModel``), else the
  caller's default (the Neon module's calibration, an export's ``scene_camera.json``, the
  Invisible defaults).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

from ..core.camera import CameraModel
from ..core.device import device_from_hardware_version
from ..core.errors import ModelError
from ..models.loading import load_bundled
from ..screen.layout import MarkerLayout
from .corrector import ModelSource
from .profiles import ENV_PROFILE, Profile, load_profile, profile_from_env

__all__ = ["ENV_CORNN", "ENV_LAYOUT", "ENV_PROFILE", "device_name", "resolve_camera", "resolve_cornn",
           "resolve_layout", "resolve_profile"]

ENV_LAYOUT = "GAZECORR_LAYOUT"
ENV_CORNN = "GAZECORR_CORNN"


def resolve_profile(profile: Profile | str | Path | None) -> Profile | None:
    """The wearer profile to use (``None``: ``$GAZECORR_PROFILE``, else no profile)."""
    if profile is None:
        return profile_from_env()
    if isinstance(profile, Profile):
        return profile
    return load_profile(profile)


def resolve_layout(layout: MarkerLayout | str | Path | None) -> MarkerLayout:
    """The marker layout (``None``: ``$GAZECORR_LAYOUT``, else the default layout)."""
    if layout is None:
        env = os.environ.get(ENV_LAYOUT)
        return MarkerLayout.from_json(env) if env else MarkerLayout.default()
    if isinstance(layout, (str, Path)):
        return MarkerLayout.from_json(layout)
    return layout


def resolve_cornn(cornn: ModelSource, device: str | None = None) -> ModelSource:
    """The CorNN to load: the argument, else ``$GAZECORR_CORNN``, else the bundled model of
    ``device`` (``None``: the default, Pupil Invisible's).

    Raises
    ------
    ModelError
        No bundled CorNN for ``device`` (the message names the device and what to do).
    """
    if cornn is None and os.environ.get(ENV_CORNN):
        return os.environ[ENV_CORNN]
    if cornn is None and device is not None:
        return load_bundled("cornn", device)
    return cornn


def device_name(hardware_version: str | None = None, info: dict | None = None) -> str:
    """The registry name (``core.device``) of the glasses: from the realtime API's
    ``Hardware.version`` ("1" Pupil Invisible, "2" Neon) or a Cloud export's ``info.json``
    (Invisible's has ``glasses_serial_number`` and ``scene_camera_serial_number``, Neon's
    ``module_serial_number``).

    Raises
    ------
    ModelError
        Neither names a known device (the message says what it saw).
    """
    if hardware_version is not None:
        name = device_from_hardware_version(hardware_version)
        if name is None:
            raise ModelError(f"the device reports hardware version {hardware_version!r}, "
                             "which names no known glasses (1: Pupil Invisible, 2: Neon); "
                             "pass the models explicitly")
        return name
    if info is not None:
        if info.get("module_serial_number") or "neon" in str(info.get("android_device_name", "")).lower():
            return "neon"
        if info.get("glasses_serial_number") or info.get("scene_camera_serial_number"):
            return "invisible"
        raise ModelError("info.json names no glasses (no glasses_serial_number for Pupil "
                         "Invisible, no module_serial_number for Neon); pass the models "
                         "explicitly")
    raise ModelError("no hardware version and no info.json: cannot tell the glasses")


def resolve_camera(scene_camera: CameraModel | str | Path | None,
                   default: Callable[[], CameraModel] = CameraModel.invisible_default
                   ) -> CameraModel:
    """The scene camera: a model as given, a ``scene_camera.json`` read, else ``default()``."""
    if isinstance(scene_camera, CameraModel):
        return scene_camera
    if scene_camera is not None:
        return CameraModel.from_scene_camera_json(scene_camera)
    return default()
