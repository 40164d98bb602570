"""Atomic files of a run folder: JSON, torch checkpoints, a plain-text log."""

from __future__ import annotations

import hashlib
import time
from pathlib import Path

from pupil_gazecorr.core.atomic import atomic_open, atomic_write_bytes, atomic_write_json
from pupil_gazecorr.core.dataset import FIXATIONS_FILE, Dataset

__all__ = ["write_json_atomic", "save_torch_atomic", "dataset_sha256", "RunLog"]


def write_json_atomic(path: str | Path, data: dict) -> None:
    """Atomic JSON (:func:`~pupil_gazecorr.core.atomic.atomic_write_json`), readable by all
    like any installed file."""
    atomic_write_json(path, data, chmod=0o644)


def save_torch_atomic(obj, path: str | Path) -> None:
    """``torch.save`` to a temp file beside ``path``, then ``os.replace``."""
    import torch

    with atomic_open(path, "wb") as fh:
        torch.save(obj, fh)


def write_bytes_atomic(path: str | Path, data: bytes) -> None:
    """Atomic bytes, mode 0644: models and cards are package data."""
    atomic_write_bytes(path, data, chmod=0o644)


def dataset_sha256(dataset: Dataset) -> str:
    """SHA-256 of the dataset's ``fixations.csv`` (or of its table as CSV when in memory)."""
    if dataset.path is not None and (dataset.path / FIXATIONS_FILE).is_file():
        h = hashlib.sha256()
        with open(dataset.path / FIXATIONS_FILE, "rb") as fh:
            for chunk in iter(lambda: fh.read(1 << 20), b""):
                h.update(chunk)
        return h.hexdigest()
    text = dataset.fixations.to_csv(index=False, lineterminator="\n")
    return hashlib.sha256(text.encode()).hexdigest()


class RunLog:
    """Appends time-stamped lines to ``train.log`` (flushed each line) and echoes nothing."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)

    def __call__(self, msg: str) -> None:
        with open(self.path, "a", encoding="utf-8") as fh:
            fh.write(f"{time.strftime('%Y-%m-%dT%H:%M:%S')} {msg}\n")
