"""Append-only JSON-lines journals whose records survive a kill.

One JSON object per line, appended and flushed (and, by default, ``fsync``-ed) before
:meth:`Journal.append` returns, so a crash or a pulled plug loses at most the record being
written. On open, the file is scanned: the intact records are kept, and a line torn by
the interruption is cut off the file (with a warning), so the next record starts on a
line of its own and the journal can be resumed again. A damaged line *before* the last
one means the file was damaged otherwise: :class:`~.errors.FormatError` (``strict``), or
the intact part ends there and the rest is cut (not strict).

The wizard's session journal, the UR collector's waypoint journal and offline
correction's pose journal are all this one class, each with its own header and policy.
"""

from __future__ import annotations

import hashlib
import json
import os
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

from .atomic import atomic_open
from .errors import FormatError

__all__ = ["Journal", "checksum"]


def checksum(record: dict[str, Any]) -> str:
    """16 hex digits of SHA-256 over the record without its ``sha`` key (sorted keys)."""
    body = {k: v for k, v in record.items() if k != "sha"}
    return hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()[:16]


def _parse(raw: bytes, with_checksum: bool) -> dict[str, Any] | None:
    """The record on one line, or None if the line is damaged (not JSON, not an object,
    or a missing or wrong checksum)."""
    try:
        rec = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError):
        return None
    if not isinstance(rec, dict):
        return None
    if with_checksum and rec.get("sha") != checksum(rec):
        return None
    return rec


class Journal:
    """An append-only JSON-lines file.

    Parameters
    ----------
    path : the ``.jsonl`` file; its folder is created.
    header : the first line of a new file (None: no header line). Of an existing file,
        its first line is read back as :attr:`header`; checking it is the caller's job.
    with_checksum : each record carries ``sha`` (:func:`checksum`); a record without the
        right one is damaged.
    strict : a damaged line before the last raises :class:`FormatError`; else the intact
        part ends at the first damaged line and everything after it is cut.
    flush_every : flush after this many appended records (1: every record).
    fsync : ``fsync`` at every flush (durable on power loss, not only on a kill).
    check_header : called with an existing file's header (None when the file has no
        readable header) after the scan and *before* anything is changed: it raises to
        refuse a journal that is not the caller's (another session, another schema).
    repair : cut a torn tail off an existing file (default). ``False`` reads the file
        and leaves it as it is; such a journal cannot be appended to.

    Attributes
    ----------
    header : dict or None
    records : list of dict
        The records after the header, in file order (a new record is added by :meth:`append`).
    dropped_tail : bool
        Whether opening cut a torn or damaged end off the file.
    """

    def __init__(self, path: str | os.PathLike[str], header: dict[str, Any] | None = None, *,
                 with_checksum: bool = False, strict: bool = True, flush_every: int = 1,
                 fsync: bool = True,
                 check_header: Callable[[dict[str, Any] | None], None] | None = None,
                 repair: bool = True) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.with_checksum = with_checksum
        self.flush_every = max(1, int(flush_every))
        self.fsync = fsync
        self.records: list[dict[str, Any]] = []
        self.dropped_tail = False
        self._fh: IO[bytes] | None = None
        self._unflushed = 0
        self._read_only = not repair
        self.header: dict[str, Any] | None = None
        if self.path.exists() and self.path.stat().st_size > 0:
            lines, intact_end = self._scan(strict, header is not None)
            if header is not None and lines:
                self.header, self.records = lines[0], lines[1:]
            elif header is None:
                self.records = lines
            if check_header is not None:
                check_header(self.header)
            if header is not None and self.header is None:
                raise FormatError(f"{self.path}: line 1: no readable header")
            if repair:
                self._repair_tail(intact_end)
        elif not repair:
            if check_header is not None:
                check_header(None)
        elif header is not None:
            self.header = dict(header)
            self._write_raw(self._line(self.header))
            self._flush(force=True)

    # --- reading ------------------------------------------------------------------------
    def _scan(self, strict: bool, has_header: bool) -> tuple[list[dict[str, Any]], int]:
        """Every intact line (header first) and the byte offset where the intact part ends."""
        data = self.path.read_bytes()
        lines = data.split(b"\n")
        if lines and lines[-1] == b"":     # the file ends in a newline: no unterminated tail
            lines.pop()
        out: list[dict[str, Any]] = []
        pos = intact_end = 0
        for i, raw in enumerate(lines, start=1):
            end = min(pos + len(raw) + 1, len(data))
            if raw.strip():
                # a header carries no checksum; every record after it does, if any does
                rec = _parse(raw, self.with_checksum and not (has_header and i == 1))
                if rec is None:
                    if i == len(lines):   # interrupted mid-write: everything before is intact
                        warnings.warn(f"{self.path}: line {i}: incomplete last record ignored",
                                      stacklevel=4)
                        break
                    if strict:
                        raise FormatError(f"{self.path}: line {i}: damaged record (not valid "
                                          "JSON, or its checksum does not match)")
                    warnings.warn(f"{self.path}: line {i}: damaged record; it and the "
                                  f"{len(lines) - i} line(s) after it are dropped", stacklevel=4)
                    break
                out.append(rec)
            pos = intact_end = end
        return out, intact_end

    def _repair_tail(self, intact_end: int) -> None:
        """Cut a torn last line off the file; end a complete last record with its newline."""
        size = self.path.stat().st_size
        if intact_end < size:
            with open(self.path, "r+b") as f:
                f.truncate(intact_end)
                f.flush()
                os.fsync(f.fileno())
            self.dropped_tail = True
        if intact_end == 0:
            return
        with open(self.path, "rb") as f:
            f.seek(-1, os.SEEK_END)
            ends_in_newline = f.read(1) == b"\n"
        if not ends_in_newline:     # last record parsed but its newline never made it
            self._write_raw(b"\n")
            self._flush(force=True)

    # --- writing ------------------------------------------------------------------------
    def _line(self, record: dict[str, Any]) -> bytes:
        return (json.dumps(record, separators=(",", ":"), allow_nan=True) + "\n").encode("utf-8")

    def _write_raw(self, data: bytes) -> None:
        if self._fh is None:
            self._fh = open(self.path, "ab")
        self._fh.write(data)
        self._unflushed += 1

    def _flush(self, force: bool = False) -> None:
        if self._fh is None or not (force or self._unflushed >= self.flush_every):
            return
        self._fh.flush()
        if self.fsync:
            os.fsync(self._fh.fileno())
        self._unflushed = 0

    def append(self, record: dict[str, Any]) -> dict[str, Any]:
        """Write one record (with its checksum, if the journal has them); returns it."""
        if self._read_only:
            raise RuntimeError(f"{self.path}: opened with repair=False (read only)")
        if self.with_checksum:
            record = {**record, "sha": checksum(record)}
        self._write_raw(self._line(record))
        self._flush()
        self.records.append(record)
        return record

    def reset(self, header: dict[str, Any] | None) -> None:
        """Start the file over, atomically: only ``header`` (if any), no records."""
        self.close()
        with atomic_open(self.path, "wb") as fh:
            if header is not None:
                fh.write(self._line(header))
        self.header = None if header is None else dict(header)
        self.records = []

    def close(self) -> None:
        """Flush what is buffered and close the file (the journal can still be appended to)."""
        if self._fh is not None:
            self._flush(force=True)
            self._fh.close()
            self._fh = None

    def __enter__(self) -> Journal:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # interpreter shutdown: nothing more to do
            pass
