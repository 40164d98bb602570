"""The plugin's correction as evaluation methods: ``cornn`` and ``cornn+calnn``.

- ``cornn``: the full pipeline (:meth:`GazeCorrector.correct_batch`) with the bundled CorNN
  and no wearer offset (ρ = 0): what a wearer gets before calibrating.
- ``cornn+calnn``: the same with ρ from the bundled CalNN on the wearer's calibration
  fixations (paper Eq. 6, :func:`~pupil_gazecorr.core.offsets.rho_from_calnn`: every
  distance weighted equally) — the paper's method, and what ``gazecorr-calibrate`` stores
  in a profile.

Both use the dataset's *nominal* intrinsics (``meta.json``), each fixation's screen plane
(through its target, with its normal), and return the corrected (θ, φ) of the test
fixations; a fixation the pipeline cannot correct (gaze off the image or its plane) is NaN.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from ...core.dataset import Dataset
from ...core.geometry import Plane
from ...core.offsets import rho_from_calnn
from ...correction.corrector import GazeCorrector
from ...correction.records import CorrectionStatus
from ...models.loading import (
    BUNDLE_COMMAND,
    BUNDLED_DIR,
    OnnxModel,
    bundled_available,
    load_bundled,
)
from ..registry import EvalContext, MethodUnavailable

FloatArray = npt.NDArray[np.float64]

_MODELS: dict[str, OnnxModel] = {}
_CORRECTORS: dict[tuple, GazeCorrector] = {}


def _model(kind: str) -> OnnxModel:
    if kind not in _MODELS:
        if not bundled_available(kind):
            raise MethodUnavailable(f"no bundled {kind} in {BUNDLED_DIR} (`{BUNDLE_COMMAND}` "
                                    "writes it)")
        _MODELS[kind] = load_bundled(kind)
    return _MODELS[kind]


def _corrector(ds: Dataset) -> GazeCorrector:
    """One corrector per camera (its undistortion table is built once), ρ = 0."""
    cam = ds.camera()
    key = (cam.camera_matrix.tobytes(), cam.dist_coefs.tobytes(), cam.width, cam.height)
    if key not in _CORRECTORS:
        _model("calnn")  # both models must be there before either method runs
        _CORRECTORS[key] = GazeCorrector(cam, cornn=_model("cornn"))
    return _CORRECTORS[key]


def correct_dataset(ds: Dataset, rho_rad: tuple[float, float] = (0.0, 0.0)) -> FloatArray:
    """Corrected (θ, φ) (N, 2) of a dataset's fixations, each on its own screen plane."""
    corr = _corrector(ds).with_rho(rho_rad)
    out = corr.correct_batch(ds.gaze_px(), Plane(ds.targets_mm(), ds.normals()))
    ok = out["status"] == CorrectionStatus.CORRECTED
    return np.where(ok[:, None], np.stack([out["theta"], out["phi"]], 1), np.nan)


def calnn_rho(calib: Dataset) -> FloatArray:
    """ρ (2,) from the bundled CalNN on calibration fixations (paper Eq. 6)."""
    if len(calib) == 0:
        raise MethodUnavailable("the wearer has no calibration fixations")
    return rho_from_calnn(_model("calnn"), calib.normals(), calib.target_angular(),
                          calib.gaze_angular(), calib.distances_mm()).offset


def method_cornn(calib: Dataset, test: Dataset, context: EvalContext | None = None) -> FloatArray:
    """Pipeline + bundled CorNN, no wearer offset (ρ = 0)."""
    _model("calnn")
    return correct_dataset(test)


def method_cornn_calnn(calib: Dataset, test: Dataset, context: EvalContext | None = None
                       ) -> FloatArray:
    """Pipeline + bundled CorNN, ρ from the bundled CalNN on the calibration set (Eq. 6)."""
    return correct_dataset(test, tuple(calnn_rho(calib)))
