"""Nothing lost: the collector's append-only journal and its atomically replaced manifest.

``<out>/collector/journal.jsonl`` is :class:`pupil_gazecorr.core.journal.Journal` with this
policy: no header line, one record per finished waypoint (committed rows or a failure)
carrying its ``sha`` checksum, flushed and ``fsync``-ed before the robot moves on, not
strict. On resume, a line cut short by a kill or failing its checksum is dropped and cut
off the file together with everything after it (:attr:`Journal.dropped_partial`), so that
waypoint is simply done again. ``manifest.json`` (temp + ``os.replace``) says which plan
the run belongs to; ``--resume`` refuses a different plan.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

from pupil_gazecorr.core import journal as _core
from pupil_gazecorr.core.atomic import atomic_write_json, read_json
from pupil_gazecorr.core.errors import FormatError


class Journal:
    """The run folder's record of finished waypoints.

    Parameters
    ----------
    out : dataset folder of the run.
    plan : the loaded plan (its ``hash`` ties the run to it).
    resume : continue an existing run; without it an existing journal is refused.
    """

    def __init__(self, out: str | Path, plan: dict, resume: bool = False) -> None:
        self.out = Path(out)
        self.dir = self.out / "collector"
        self.path = self.dir / "journal.jsonl"
        self.manifest_path = self.dir / "manifest.json"
        self.events_path = self.dir / "events.log"
        self.plan = plan
        if self.manifest_path.exists():
            if not resume:
                raise FormatError(f"{self.out}: a collection run already exists here; "
                                  "pass --resume to continue it or choose another folder")
            manifest = read_json(self.manifest_path)
            if manifest.get("plan_hash") != plan["hash"]:
                used = str(manifest.get("plan_hash", "?"))[:12]
                raise FormatError(f"{self.manifest_path}: this run used plan {used}, not "
                                  f"{plan['hash'][:12]}: the plan changed; resume refused")
        elif self.path.exists():
            raise FormatError(f"{self.out}: journal without manifest; cannot continue safely "
                              "(move it away or choose another folder)")
        self._journal = _core.Journal(self.path, None, with_checksum=True, strict=False,
                                      fsync=True)
        self.entries: dict[int, dict] = {int(e["waypoint"]): e for e in self._journal.records}
        self.dropped_partial = self._journal.dropped_tail
        self.write_manifest("running")

    def done(self, waypoint_id: int, retry_failed: bool = False) -> bool:
        e = self.entries.get(waypoint_id)
        return e is not None and (e["status"] == "ok" or not retry_failed)

    def commit(self, waypoint_id: int, status: str, rows: list[dict] | None = None,
               reason: str = "") -> None:
        """Append one finished waypoint and fsync it; then update the manifest."""
        entry = {"waypoint": int(waypoint_id), "status": status, "time": time.time(),
                 "rows": rows or [], "reason": reason}
        entry = self._journal.append(entry)
        self.entries[int(waypoint_id)] = entry
        self.write_manifest("running")

    def event(self, message: str) -> None:
        with open(self.events_path, "a") as f:
            f.write(f"{time.strftime('%Y-%m-%dT%H:%M:%S')} {message}\n")
            f.flush()
            os.fsync(f.fileno())

    def rows(self) -> list[dict]:
        """Rows of every committed waypoint, in plan order, each waypoint once."""
        order = {w["id"]: i for i, w in enumerate(self.plan["waypoints"])}
        ok = [e for e in self.entries.values() if e["status"] == "ok"]
        return [r for e in sorted(ok, key=lambda e: order.get(e["waypoint"], 1 << 30)) for r in e["rows"]]

    def summary(self) -> dict:
        failed = {k: e["reason"] for k, e in self.entries.items() if e["status"] != "ok"}
        return {"n_waypoints": len(self.plan["waypoints"]),
                "n_committed": sum(e["status"] == "ok" for e in self.entries.values()),
                "n_failed": len(failed), "failed": failed}

    def write_manifest(self, status: str, **extra) -> None:
        atomic_write_json(self.manifest_path, {"plan_hash": self.plan["hash"], "status": status,
                                               "updated": time.time(), **self.summary(), **extra})
