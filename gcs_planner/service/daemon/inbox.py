"""A watched inbox folder of plan-request JSON files, for scripts that do not speak HTTP.

Drop ``NAME.json`` (the body of ``POST /v1/plans``) into the inbox.  The watcher moves it to
``processing/`` and queues the plan; when the plan ends it moves the file to ``done/`` with
``NAME.result.json`` (plan id, state, status) beside it, or to ``failed/`` with
``NAME.error.json`` (what was wrong: the invalid field, or the planner's error).  Files are
picked up once: the plan id is recorded in ``processing/NAME.plan-id`` so a restart neither loses
nor duplicates them.  Files still being written are skipped until they parse (or 5 s pass).
"""

from __future__ import annotations

import json
import logging
import threading
import time
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from gcs_planner.service.daemon.models import PlanRequestBody
from gcs_planner.service.daemon.store import TERMINAL_PLAN_STATES, PlanRecord, PlanState

log = logging.getLogger(__name__)

_SETTLE_S = 5.0


def validation_errors(exc: ValidationError) -> list[dict[str, Any]]:
    return [{"loc": list(e.get("loc", ())), "msg": e.get("msg", ""), "type": e.get("type", "")}
            for e in exc.errors(include_url=False, include_context=False)]


class InboxWatcher:
    """Polls ``inbox_dir`` every ``poll_s`` seconds (see module docstring)."""

    def __init__(self, daemon, inbox_dir: Path, *, poll_s: float = 0.5) -> None:
        self._daemon = daemon
        self.dir = Path(inbox_dir)
        self.processing = self.dir / "processing"
        self.done = self.dir / "done"
        self.failed = self.dir / "failed"
        for d in (self.dir, self.processing, self.done, self.failed):
            d.mkdir(parents=True, exist_ok=True)
        self._poll_s = poll_s
        self._stop = threading.Event()
        self._first_seen: dict[str, float] = {}
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._run, name="inbox", daemon=True)
        daemon.add_plan_listener(self._on_plan_finished)

    def start(self) -> None:
        self._resume()
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=3.0)

    # ------------------------------------------------------------------ polling
    def _run(self) -> None:
        while not self._stop.wait(self._poll_s):
            try:
                self.scan()
            except OSError as exc:
                log.warning("inbox scan failed: %s", exc)

    def scan(self) -> None:
        for path in sorted(self.dir.glob("*.json")):
            if path.is_file():
                self._take(path)

    def _take(self, path: Path) -> None:
        name = path.name
        try:
            text = path.read_text(encoding="utf-8")
            data = json.loads(text)
        except (OSError, UnicodeDecodeError, ValueError) as exc:
            first = self._first_seen.setdefault(name, time.monotonic())
            if time.monotonic() - first < _SETTLE_S:
                return  # maybe still being written
            self._fail_file(path, {"error": f"not a JSON document: {exc}"})
            return
        self._first_seen.pop(name, None)
        try:
            body = PlanRequestBody.model_validate(data)
        except ValidationError as exc:
            self._fail_file(path, {"error": "invalid request", "detail": validation_errors(exc)})
            return
        from gcs_planner.service.daemon.core import RequestRejected

        target = self.processing / name
        path.replace(target)
        try:
            rec = self._daemon.submit_plan(body.normalized(), source=f"inbox:{name}")
        except RequestRejected as exc:
            self._fail_file(target, {"error": "invalid request", "detail": [
                {"loc": [f], "msg": m, "type": "value_error"} for f, m in exc.problems]})
            return
        (self.processing / (name + ".plan-id")).write_text(rec.id)
        self._daemon.event("inbox.taken", plan_id=rec.id, data={"file": name})
        current = self._daemon.store.get_plan(rec.id)
        if current is not None and current.state in TERMINAL_PLAN_STATES:
            self._on_plan_finished(current)

    def _fail_file(self, path: Path, error: dict[str, Any]) -> None:
        target = self.failed / path.name
        path.replace(target)
        (self.failed / (path.stem + ".error.json")).write_text(json.dumps(error, indent=2))
        self._daemon.event("inbox.rejected", data={"file": path.name, **error},
                           level=logging.WARNING)

    # ------------------------------------------------------------ completion
    def _on_plan_finished(self, rec: PlanRecord) -> None:
        if not rec.source.startswith("inbox:") or rec.state not in TERMINAL_PLAN_STATES:
            return
        name = rec.source[len("inbox:"):]
        with self._lock:
            src = self.processing / name
            marker = self.processing / (name + ".plan-id")
            if not src.exists():
                return
            stem = Path(name).stem
            summary = {"plan_id": rec.id, "state": rec.state.value, "status": rec.status,
                       "verified": rec.verified, "url": f"/v1/plans/{rec.id}"}
            if rec.state is PlanState.DONE:
                src.replace(self.done / name)
                (self.done / f"{stem}.result.json").write_text(json.dumps(summary, indent=2))
            else:
                src.replace(self.failed / name)
                summary["error"] = rec.error
                (self.failed / f"{stem}.error.json").write_text(json.dumps(summary, indent=2))
            marker.unlink(missing_ok=True)

    def _resume(self) -> None:
        """After a restart: files whose plan already ended are moved; others wait for it."""
        for marker in self.processing.glob("*.plan-id"):
            plan_id = marker.read_text().strip()
            rec = self._daemon.store.get_plan(plan_id)
            src = self.processing / marker.name[: -len(".plan-id")]
            if rec is None and src.exists():
                src.replace(self.dir / src.name)  # never queued: take it again
                marker.unlink(missing_ok=True)
            elif rec is not None and rec.state in TERMINAL_PLAN_STATES:
                self._on_plan_finished(rec)
        for src in self.processing.glob("*.json"):
            if not (self.processing / (src.name + ".plan-id")).exists():
                # taken but its plan id was never written (crash in between): look it up
                recs = [r for r in self._daemon.store.list_plans(limit=100000)
                        if r.source == f"inbox:{src.name}"]
                if recs:
                    (self.processing / (src.name + ".plan-id")).write_text(recs[-1].id)
                    if recs[-1].state in TERMINAL_PLAN_STATES:
                        self._on_plan_finished(recs[-1])
                else:
                    src.replace(self.dir / src.name)
