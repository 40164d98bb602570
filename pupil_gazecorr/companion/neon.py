"""The simulated Neon: a typical scene camera, and its ``calibration.bin`` record."""

from __future__ import annotations

import zlib

import numpy as np

from ..core.camera import CameraModel
from ..core.device import NEON_CAMERA_MATRIX, NEON_DIST_COEFS

__all__ = ["NEON_CAMERA_MATRIX", "NEON_DIST_COEFS", "neon_calibration_bytes", "neon_camera"]


def neon_camera() -> CameraModel:
    """A typical Neon scene camera (1600 × 1200), as a ``calibration.bin`` would state it."""
    return CameraModel(NEON_CAMERA_MATRIX, NEON_DIST_COEFS, 1600, 1200, source="neon:sim001",
                       serial="sim001")


def neon_calibration_bytes(camera: CameraModel, serial: str = "sim001") -> bytes:
    """An 803-byte Neon ``calibration.bin`` record for this scene camera (CRC32 at the end)."""
    from pupil_labs.neon_recording.calib import Calibration

    rec = np.zeros((), dtype=Calibration.dtype)
    rec["version"] = 1
    rec["serial"] = serial.encode()[:6]
    rec["scene_camera_matrix"] = camera.camera_matrix
    rec["scene_distortion_coefficients"] = camera.dist_coefs[:8]
    eye_k = np.array([[140.0, 0, 96.0], [0, 140.0, 96.0], [0, 0, 1]])
    for side, x in (("right", -32.0), ("left", 32.0)):
        rec[f"{side}_camera_matrix"] = eye_k
        ext = np.eye(4)
        ext[0, 3] = x
        rec[f"{side}_extrinsics_affine_matrix"] = ext
    rec["scene_extrinsics_affine_matrix"] = np.eye(4)
    raw = bytearray(rec.tobytes())
    raw[-4:] = (zlib.crc32(bytes(raw[:-4])) & 0xFFFFFFFF).to_bytes(4, "little")
    return bytes(raw)
