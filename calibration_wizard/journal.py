"""The session journal: every recorded point on disk before the wizard moves on.

The journal is :class:`pupil_gazecorr.core.journal.Journal` with this policy: a header
line (``schema`` and the ``session_key`` of plan, screen and device), then one record per
event — a recorded fixation, a redo, the result; strict (a damaged line before the last is
a :class:`FormatError` naming the line), no checksums, flushed and ``fsync``-ed per
record, so a crash or a pulled plug loses at most the point being recorded. A torn last
line is ignored with a warning and cut off the file when the session resumes. A journal of
another session is refused before the file is touched. On resume, the last record of a
target wins (a redo appends a newer one).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pupil_gazecorr.core import journal as _core
from pupil_gazecorr.core.errors import FormatError

SCHEMA = "gazecorr.wizard-journal/1"


def _check_schema(path: Path, header: dict[str, Any] | None) -> None:
    if not header or header.get("schema") != SCHEMA:
        raise FormatError(f"{path}: line 1: not a wizard journal (schema {SCHEMA!r} expected)")


class Journal(_core.Journal):
    """Append-only, fsync-per-record session log.

    Parameters
    ----------
    path : the ``journal.jsonl`` file; its folder is created.
    header : written as the first line when the file is new; when it exists, its header
        must have the same ``session_key`` (else a :class:`FormatError` says why).
    """

    def __init__(self, path: str | Path, header: dict[str, Any]):
        want = header.get("session_key")
        where = Path(path)

        def ours(found: dict[str, Any] | None) -> None:
            # called before the file is changed: a journal not ours is refused untouched
            _check_schema(where, found)
            assert found is not None
            if found.get("session_key") != want:
                raise FormatError(
                    f"{where}: line 1: journal belongs to session {found.get('session_key')!r}, "
                    f"not {want!r}; use another session folder or --fresh")

        super().__init__(path, {"schema": SCHEMA, **header}, strict=True, fsync=True,
                         check_header=ours)

    def points(self, phase: str | None = None) -> dict[str, dict[str, Any]]:
        """The current recorded fixations by target key (last record wins; redo removes)."""
        out: dict[str, dict[str, Any]] = {}
        for r in self.records:
            if r.get("type") == "point" and (phase is None or r.get("phase") == phase):
                out[r["key"]] = r
            elif r.get("type") == "redo":
                for key in r.get("keys", []):
                    out.pop(key, None)
        return out


def read_journal(path: str | Path) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """Read a journal: (header, records). A torn *last* line is dropped with a warning.

    The file is not changed; :class:`Journal` cuts the torn line off when it opens the file.
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such journal")
    reader = _core.Journal(path, {"schema": SCHEMA}, strict=True, repair=False,
                           check_header=lambda found: _check_schema(path, found))
    assert reader.header is not None
    return reader.header, reader.records
