"""Choosing what a correction runs with: the camera, the wearer profile, the marker layout
and the CorNN, from an argument, else the environment, else the default.

The one place these choices are made, for the drop-in (:mod:`pupil_gazecorr.simple`) and
offline correction (:mod:`pupil_gazecorr.cloud`) alike:

- profile: the argument (a :class:`~.profiles.Profile`, a name or a path), else
  ``$GAZECORR_PROFILE``, else none (ρ = 0);
- layout: the argument (a :class:`~pupil_gazecorr.screen.layout.MarkerLayout` or a layout
  JSON path), else ``$GAZECORR_LAYOUT``, else ``MarkerLayout.default()``;
- CorNN: the argument, else ``$GAZECORR_CORNN``, else the bundled model;
- camera: the argument (a ``scene_camera.json`` path or a ``CameraModel``), else the
  caller's default (the Neon module's calibration, an export's ``scene_camera.json``, the
  Invisible defaults).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

from ..core.camera import CameraModel
from ..screen.layout import MarkerLayout
from .corrector import ModelSource
from .profiles import ENV_PROFILE, Profile, load_profile, profile_from_env

__all__ = ["ENV_CORNN", "ENV_LAYOUT", "ENV_PROFILE", "resolve_camera", "resolve_cornn",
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


def resolve_cornn(cornn: ModelSource) -> ModelSource:
    """The CorNN to load (``None``: ``$GAZECORR_CORNN`` if set, else ``None`` = bundled)."""
    if cornn is None and os.environ.get(ENV_CORNN):
        return os.environ[ENV_CORNN]
    return cornn


def resolve_camera(scene_camera: CameraModel | str | Path | None,
                   default: Callable[[], CameraModel] = CameraModel.invisible_default
                   ) -> CameraModel:
    """The scene camera: a model as given, a ``scene_camera.json`` read, else ``default()``."""
    if isinstance(scene_camera, CameraModel):
        return scene_camera
    if scene_camera is not None:
        return CameraModel.from_scene_camera_json(scene_camera)
    return default()
