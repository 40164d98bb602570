"""The ONNX models: the contract (:mod:`.contract`), loading and validation
(:mod:`.loading`) and the bundled CorNN/CalNN with their cards (``assets/``)."""

from .loading import (
    BUNDLE_COMMAND,
    BUNDLED_DIR,
    OnnxModel,
    bundled_available,
    bundled_path,
    load_bundled,
    load_model,
)

__all__ = ["BUNDLED_DIR", "BUNDLE_COMMAND", "OnnxModel", "bundled_available", "bundled_path",
           "load_bundled", "load_model"]
