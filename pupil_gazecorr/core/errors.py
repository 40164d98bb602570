"""Exceptions the package raises for bad input: each names the file, row and column."""


class GazeCorrError(Exception):
    """Base class of pupil-gazecorr's own errors."""


class FormatError(GazeCorrError, ValueError):
    """A file (CSV, JSON, ONNX, calibration record) is malformed; the message says where."""


class ModelError(GazeCorrError):
    """An ONNX model is missing, corrupt, or does not match the metadata contract."""


class ProfileError(GazeCorrError):
    """A wearer profile is missing, corrupt or of an unknown schema version."""
