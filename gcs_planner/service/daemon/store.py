"""SQLite persistence of the daemon: plan requests and results, upload jobs, events.

One database file (``gcs-planner.db``) in the data directory, in WAL mode with
``synchronous=NORMAL`` and every state change committed at once, so a ``kill -9`` loses at most
the change being written.  After a crash :meth:`Store.recover` makes the recorded states
truthful: a plan or upload that was running is marked ``interrupted`` (never ``done``), and
queued plans are returned so the daemon can resume them.

The store is shared by the HTTP handlers, the plan-pool callbacks and the vehicle threads; one
connection guarded by a lock keeps that simple (every statement is short).
"""

from __future__ import annotations

import json
import sqlite3
import threading
import time
from dataclasses import dataclass
from enum import Enum
from pathlib import Path
from typing import Any

from gcs_planner.errors import ConfigError
from gcs_planner.service.daemon.datadir import private_file, tighten

DB_FILE_NAME = "gcs-planner.db"


class PlanState(Enum):
    """Life cycle of a plan request."""

    QUEUED = "queued"
    PLANNING = "planning"
    DONE = "done"
    FAILED = "failed"
    INTERRUPTED = "interrupted"


class UploadState(Enum):
    """Life cycle of an upload job."""

    QUEUED = "queued"
    UPLOADING = "uploading"
    STARTING = "starting"
    FLYING = "flying"  # started and followed by the flight watch until the mission's end
    DONE = "done"
    FAILED = "failed"
    INTERRUPTED = "interrupted"


TERMINAL_PLAN_STATES = frozenset({PlanState.DONE, PlanState.FAILED, PlanState.INTERRUPTED})
TERMINAL_UPLOAD_STATES = frozenset({UploadState.DONE, UploadState.FAILED, UploadState.INTERRUPTED})

_SCHEMA = """
CREATE TABLE IF NOT EXISTS plans (
    id TEXT PRIMARY KEY,
    created_s REAL NOT NULL,
    updated_s REAL NOT NULL,
    state TEXT NOT NULL,
    source TEXT NOT NULL,
    request_json TEXT NOT NULL,
    progress_json TEXT,
    status TEXT,
    verified INTEGER,
    plan_json TEXT,
    files_json TEXT,
    error TEXT
);
CREATE INDEX IF NOT EXISTS plans_state ON plans(state);
CREATE TABLE IF NOT EXISTS uploads (
    id TEXT PRIMARY KEY,
    plan_id TEXT NOT NULL REFERENCES plans(id),
    created_s REAL NOT NULL,
    updated_s REAL NOT NULL,
    state TEXT NOT NULL,
    source TEXT NOT NULL,
    request_json TEXT NOT NULL,
    progress_json TEXT,
    result_json TEXT,
    error TEXT
);
CREATE INDEX IF NOT EXISTS uploads_state ON uploads(state);
CREATE TABLE IF NOT EXISTS events (
    seq INTEGER PRIMARY KEY AUTOINCREMENT,
    t_s REAL NOT NULL,
    kind TEXT NOT NULL,
    plan_id TEXT,
    upload_id TEXT,
    system_id INTEGER,
    data_json TEXT
);
"""


@dataclass(frozen=True)
class PlanRecord:
    """One plan request as stored."""

    id: str
    created_s: float
    updated_s: float
    state: PlanState
    source: str
    request: dict[str, Any]
    progress: dict[str, Any] | None
    status: str | None
    verified: bool | None
    plan_json: dict[str, Any] | None
    files: list[str] | None
    error: str | None


@dataclass(frozen=True)
class UploadRecord:
    """One upload job as stored."""

    id: str
    plan_id: str
    created_s: float
    updated_s: float
    state: UploadState
    source: str
    request: dict[str, Any]
    progress: dict[str, Any] | None
    result: dict[str, Any] | None
    error: str | None


def _dump(value: Any) -> str | None:
    return None if value is None else json.dumps(value, separators=(",", ":"), allow_nan=False)


def _load(text: str | None) -> Any:
    return None if text is None else json.loads(text)


class Store:
    """The daemon's SQLite store.

    Parameters
    ----------
    path : Path
        Database file (created with its tables when absent).
    clock : callable, optional
        Wall clock in seconds since the epoch (injected by tests).
    """

    def __init__(self, path: Path, *, clock=time.time) -> None:
        self.path = Path(path)
        self._clock = clock
        self._lock = threading.RLock()
        try:
            # mode 600 before SQLite opens it: its -wal and -shm files take the database's mode
            private_file(self.path)
            self._db = sqlite3.connect(
                str(self.path), check_same_thread=False, isolation_level=None, timeout=10.0
            )
        except (sqlite3.Error, OSError) as exc:
            raise ConfigError(f"data dir: cannot open database {self.path}: {exc}") from exc
        self._db.row_factory = sqlite3.Row
        with self._lock:
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.execute("PRAGMA synchronous=NORMAL")
            self._db.execute("PRAGMA foreign_keys=ON")
            self._db.executescript(_SCHEMA)
        for suffix in ("-wal", "-shm"):
            tighten(self.path.with_name(self.path.name + suffix))

    def close(self) -> None:
        with self._lock:
            self._db.close()

    @property
    def journal_mode(self) -> str:
        with self._lock:
            return str(self._db.execute("PRAGMA journal_mode").fetchone()[0])

    # ------------------------------------------------------------------ plans
    def insert_plan(self, plan_id: str, request: dict[str, Any], *, source: str) -> PlanRecord:
        now = self._clock()
        with self._lock:
            self._db.execute(
                "INSERT INTO plans (id, created_s, updated_s, state, source, request_json) "
                "VALUES (?, ?, ?, ?, ?, ?)",
                (plan_id, now, now, PlanState.QUEUED.value, source, _dump(request)),
            )
            self._event_locked("plan.queued", plan_id=plan_id, data={"source": source})
        return self.get_plan(plan_id)  # type: ignore[return-value]

    def set_plan_state(
        self,
        plan_id: str,
        state: PlanState,
        *,
        status: str | None = None,
        verified: bool | None = None,
        plan_json: dict[str, Any] | None = None,
        files: list[str] | None = None,
        error: str | None = None,
        progress: dict[str, Any] | None = None,
        only_if: frozenset[PlanState] | None = None,
    ) -> bool:
        """Move a plan to ``state`` (and record its result and final ``progress``); ``only_if``
        guards the transition.

        Returns whether the row changed.
        """
        with self._lock:
            row = self._db.execute("SELECT state FROM plans WHERE id = ?", (plan_id,)).fetchone()
            if row is None:
                return False
            if only_if is not None and PlanState(row["state"]) not in only_if:
                return False
            self._db.execute(
                "UPDATE plans SET state = ?, updated_s = ?, status = COALESCE(?, status), "
                "verified = COALESCE(?, verified), plan_json = COALESCE(?, plan_json), "
                "files_json = COALESCE(?, files_json), error = COALESCE(?, error), "
                "progress_json = COALESCE(?, progress_json) WHERE id = ?",
                (
                    state.value,
                    self._clock(),
                    status,
                    None if verified is None else int(verified),
                    _dump(plan_json),
                    _dump(files),
                    error,
                    _dump(progress),
                    plan_id,
                ),
            )
            data: dict[str, Any] = {}
            if status is not None:
                data["status"] = status
            if error is not None:
                data["error"] = error
            self._event_locked(f"plan.{state.value}", plan_id=plan_id, data=data or None)
        return True

    def _set_progress(self, table: str, row_id: str, progress: dict[str, Any]) -> None:
        assert table in ("plans", "uploads")
        with self._lock:
            self._db.execute(
                f"UPDATE {table} SET progress_json = ?, updated_s = ? WHERE id = ?",
                (_dump(progress), self._clock(), row_id),
            )

    def _get_row(self, table: str, row_id: str):
        assert table in ("plans", "uploads")
        with self._lock:
            return self._db.execute(f"SELECT * FROM {table} WHERE id = ?", (row_id,)).fetchone()

    def set_plan_progress(self, plan_id: str, progress: dict[str, Any]) -> None:
        """Progress of a queued or planning plan; a report that trails the plan's end (the
        worker's queue can lag its result) is dropped, so the final progress stands."""
        with self._lock:
            self._db.execute(
                "UPDATE plans SET progress_json = ?, updated_s = ? WHERE id = ? "
                "AND state IN (?, ?)",
                (_dump(progress), self._clock(), plan_id, PlanState.QUEUED.value,
                 PlanState.PLANNING.value),
            )

    def get_plan(self, plan_id: str) -> PlanRecord | None:
        row = self._get_row("plans", plan_id)
        return None if row is None else _plan_from_row(row)

    def list_plans(self, *, state: PlanState | None = None, limit: int = 1000) -> list[PlanRecord]:
        with self._lock:
            if state is None:
                rows = self._db.execute(
                    "SELECT * FROM plans ORDER BY created_s, id LIMIT ?", (limit,)
                ).fetchall()
            else:
                rows = self._db.execute(
                    "SELECT * FROM plans WHERE state = ? ORDER BY created_s, id LIMIT ?",
                    (state.value, limit),
                ).fetchall()
        return [_plan_from_row(r) for r in rows]

    # ---------------------------------------------------------------- uploads
    def insert_upload(
        self, upload_id: str, plan_id: str, request: dict[str, Any], *, source: str
    ) -> UploadRecord:
        now = self._clock()
        with self._lock:
            self._db.execute(
                "INSERT INTO uploads (id, plan_id, created_s, updated_s, state, source, "
                "request_json) VALUES (?, ?, ?, ?, ?, ?, ?)",
                (upload_id, plan_id, now, now, UploadState.QUEUED.value, source, _dump(request)),
            )
            self._event_locked(
                "upload.queued",
                plan_id=plan_id,
                upload_id=upload_id,
                system_id=request.get("system_id"),
                data={"source": source},
            )
        return self.get_upload(upload_id)  # type: ignore[return-value]

    def set_upload_state(
        self,
        upload_id: str,
        state: UploadState,
        *,
        result: dict[str, Any] | None = None,
        error: str | None = None,
    ) -> None:
        with self._lock:
            row = self._db.execute(
                "SELECT plan_id, request_json FROM uploads WHERE id = ?", (upload_id,)
            ).fetchone()
            if row is None:
                return
            self._db.execute(
                "UPDATE uploads SET state = ?, updated_s = ?, result_json = COALESCE(?, "
                "result_json), error = COALESCE(?, error) WHERE id = ?",
                (state.value, self._clock(), _dump(result), error, upload_id),
            )
            self._event_locked(
                f"upload.{state.value}",
                plan_id=row["plan_id"],
                upload_id=upload_id,
                system_id=_load(row["request_json"]).get("system_id"),
                data=None if error is None else {"error": error},
            )

    def set_upload_progress(self, upload_id: str, progress: dict[str, Any]) -> None:
        self._set_progress("uploads", upload_id, progress)

    def get_upload(self, upload_id: str) -> UploadRecord | None:
        row = self._get_row("uploads", upload_id)
        return None if row is None else _upload_from_row(row)

    def list_uploads(
        self, *, plan_id: str | None = None, state: UploadState | None = None
    ) -> list[UploadRecord]:
        query, args = "SELECT * FROM uploads", []
        where = []
        if plan_id is not None:
            where.append("plan_id = ?")
            args.append(plan_id)
        if state is not None:
            where.append("state = ?")
            args.append(state.value)
        if where:
            query += " WHERE " + " AND ".join(where)
        query += " ORDER BY created_s, id"
        with self._lock:
            rows = self._db.execute(query, args).fetchall()
        return [_upload_from_row(r) for r in rows]

    # ----------------------------------------------------------------- events
    def add_event(
        self,
        kind: str,
        *,
        plan_id: str | None = None,
        upload_id: str | None = None,
        system_id: int | None = None,
        data: dict[str, Any] | None = None,
    ) -> None:
        with self._lock:
            self._event_locked(
                kind, plan_id=plan_id, upload_id=upload_id, system_id=system_id, data=data
            )

    def _event_locked(self, kind, *, plan_id=None, upload_id=None, system_id=None, data=None):
        self._db.execute(
            "INSERT INTO events (t_s, kind, plan_id, upload_id, system_id, data_json) "
            "VALUES (?, ?, ?, ?, ?, ?)",
            (self._clock(), kind, plan_id, upload_id, system_id, _dump(data)),
        )

    def list_events(self, *, plan_id: str | None = None, upload_id: str | None = None,
                    limit: int = 1000) -> list[dict[str, Any]]:
        """Recent events (oldest of them first), of one plan and/or one upload job."""
        where, args = [], []
        for column, value in (("plan_id", plan_id), ("upload_id", upload_id)):
            if value is not None:
                where.append(f"{column} = ?")
                args.append(value)
        sql = ("SELECT * FROM events" + (" WHERE " + " AND ".join(where) if where else "")
               + " ORDER BY seq DESC LIMIT ?")
        with self._lock:
            rows = self._db.execute(sql, (*args, limit)).fetchall()
        return [
            {
                "seq": r["seq"],
                "t_s": r["t_s"],
                "kind": r["kind"],
                "plan_id": r["plan_id"],
                "upload_id": r["upload_id"],
                "system_id": r["system_id"],
                "data": _load(r["data_json"]),
            }
            for r in reversed(rows)
        ]

    # --------------------------------------------------------------- recovery
    def recover(self) -> tuple[list[PlanRecord], list[UploadRecord]]:
        """Make states truthful after an unclean stop.

        Plans that were ``planning`` and uploads that were ``uploading``/``starting``/``flying`` are marked
        ``interrupted`` (their outcome is unknown, so they are never reported done).  Returns the
        plans and uploads still ``queued``, which the daemon resumes.
        """
        with self._lock:
            for row in self._db.execute(
                "SELECT id FROM plans WHERE state = ?", (PlanState.PLANNING.value,)
            ).fetchall():
                self.set_plan_state(
                    row["id"], PlanState.INTERRUPTED, error="daemon stopped while planning"
                )
            for row in self._db.execute(
                "SELECT id FROM uploads WHERE state IN (?, ?, ?)",
                (UploadState.UPLOADING.value, UploadState.STARTING.value,
                 UploadState.FLYING.value),
            ).fetchall():
                self.set_upload_state(
                    row["id"], UploadState.INTERRUPTED, error="daemon stopped during the upload"
                )
        return self.list_plans(state=PlanState.QUEUED), self.list_uploads(state=UploadState.QUEUED)


def _plan_from_row(row: sqlite3.Row) -> PlanRecord:
    return PlanRecord(
        id=row["id"],
        created_s=row["created_s"],
        updated_s=row["updated_s"],
        state=PlanState(row["state"]),
        source=row["source"],
        request=_load(row["request_json"]),
        progress=_load(row["progress_json"]),
        status=row["status"],
        verified=None if row["verified"] is None else bool(row["verified"]),
        plan_json=_load(row["plan_json"]),
        files=_load(row["files_json"]),
        error=row["error"],
    )


def _upload_from_row(row: sqlite3.Row) -> UploadRecord:
    return UploadRecord(
        id=row["id"],
        plan_id=row["plan_id"],
        created_s=row["created_s"],
        updated_s=row["updated_s"],
        state=UploadState(row["state"]),
        source=row["source"],
        request=_load(row["request_json"]),
        progress=_load(row["progress_json"]),
        result=_load(row["result_json"]),
        error=row["error"],
    )
