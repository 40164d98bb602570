"""Fixtures for the screen-pose tests: the default camera and layout, frames at known poses."""

from __future__ import annotations

import numpy as np
import pytest

from pupil_gazecorr.core.camera import CameraModel
from pupil_gazecorr.core.geometry import rotation_from_rvec
from pupil_gazecorr.screen import MarkerLayout
from pupil_gazecorr.sim.render import pose_looking_at, render_scene


@pytest.fixture(scope="session")
def camera() -> CameraModel:
    return CameraModel.invisible_default()


@pytest.fixture(scope="session")
def layout() -> MarkerLayout:
    return MarkerLayout.default()


def _pose_errors(pose, rvec, tvec) -> tuple[float, float]:
    """(centre position error in mm, normal direction error in degrees) of an estimated pose."""
    n_true = rotation_from_rvec(np.asarray(rvec, float))[:, 2]
    cosang = float(np.clip(n_true @ pose.rotation[:, 2], -1.0, 1.0))
    return float(np.linalg.norm(pose.tvec - np.asarray(tvec, float))), float(np.degrees(np.arccos(cosang)))


def _degrade(image: np.ndarray, noise_sd: float, blur_sigma: float, seed: int) -> np.ndarray:
    """Gaussian blur (defocus, motion) then sensor noise, in that order as in a camera."""
    import cv2

    out = image
    if blur_sigma > 0:
        out = cv2.GaussianBlur(out, (0, 0), blur_sigma)
    if noise_sd > 0:
        rng = np.random.default_rng(seed)
        out = np.clip(out + rng.normal(0.0, noise_sd, out.shape), 0, 255).astype(np.uint8)
    return out


@pytest.fixture(scope="session")
def pose_errors():
    """``pose_errors(pose, rvec, tvec) -> (mm, degrees)``."""
    return _pose_errors


@pytest.fixture(scope="session")
def degrade():
    """``degrade(image, noise_sd, blur_sigma, seed) -> image``."""
    return _degrade


@pytest.fixture(scope="session")
def frame_at(camera, layout):
    """``frame_at(distance, tilt, roll, offset_frac, **render_kwargs) -> (image, rvec, tvec)``."""

    def make(distance_mm, tilt_deg=(0.0, 0.0), roll_deg=0.0, offset_frac=(0.0, 0.0), **kwargs):
        centre = (distance_mm * offset_frac[0], distance_mm * offset_frac[1], distance_mm)
        rvec, tvec = pose_looking_at(distance_mm, tilt_deg, roll_deg, center_mm=centre)
        return render_scene(camera, kwargs.pop("layout", layout), rvec, tvec, **kwargs), rvec, tvec

    return make
