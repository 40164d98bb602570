"""Exceptions the package raises for bad input: each names the file, row and column."""


class GazeCorrError(Exception):
    """Base class of pupil-gazecorr's own errors."""


class FormatError(GazeCorrError, ValueError):
    """A file (CSV, JSON, ONNX, calibration record) is malformed; the message says where."""


class ModelError(GazeCorrError):
    """An ONNX model is missing, corrupt, or does not match the metadata contract."""


class ProfileError(GazeCorrError):
    """A wearer profile is missing, corrupt or of an unknown schema version."""


#: What a command line reports as bad input or a bad environment (one line, exit 2), not a
#: bug. A ``FormatError`` is also a ``ValueError``; a bare ``ValueError`` from deep inside is
#: a bug (its input should have been checked where it entered) and shows its traceback.
EXPECTED_ERRORS: tuple[type[BaseException], ...] = (GazeCorrError, OSError, UnicodeError)


def one_line(exc: BaseException) -> str:
    """An expected error as one line: the file and the reason for an ``OSError``, the byte
    for bytes that are not text, else the message with its whitespace folded."""
    if isinstance(exc, OSError) and exc.filename is not None and exc.strerror:
        where = exc.filename if exc.filename2 is None else f"{exc.filename} → {exc.filename2}"
        return f"{where}: {exc.strerror}"
    if isinstance(exc, UnicodeDecodeError):
        return f"not UTF-8 text (byte {exc.start}): {exc.reason}"
    text = " ".join(str(exc).split())
    return text or type(exc).__name__
