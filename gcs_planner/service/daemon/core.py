"""The daemon's core: plan jobs, upload jobs, the automated-upload policy, recovery.

:class:`Daemon` wires the store, the planning process pool, the vehicle sessions and the inbox
watcher together; the HTTP app (``app.py``) is a thin layer over it.  Every state change goes to
the store first, then to the structured log (one JSON line per event, with the plan, upload and
vehicle ids).
"""

from __future__ import annotations

import concurrent.futures as cf
import logging
import secrets
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from gcs_planner.errors import FlightAborted, PlanFileError, PlannerError, PreflightFailed
from gcs_planner.link.fleet import TransportFactory, VehicleManager, default_transport_factory
from gcs_planner.service.daemon.datadir import private_dir
from gcs_planner.service.daemon.jobs import PlanRunner, _jsonable
from gcs_planner.service.daemon.settings import DaemonSettings
from gcs_planner.service.daemon.store import (
    DB_FILE_NAME,
    PlanRecord,
    PlanState,
    Store,
    UploadRecord,
    UploadState,
)

log = logging.getLogger(__name__)
events_log = logging.getLogger("gcs_planner.service.daemon.events")


class Conflict(PlannerError):
    """A request that cannot be served in the resource's current state (HTTP 409)."""


class NotFound(PlannerError, LookupError):
    """No such plan, upload or file (HTTP 404)."""


class RequestRejected(PlannerError, ValueError):
    """A well-formed request whose values cannot be planned (HTTP 422); names the fields."""

    def __init__(self, problems: list[tuple[str, str]]) -> None:
        self.problems = problems
        super().__init__("; ".join(f"{f}: {m}" for f, m in problems))


def new_id(prefix: str) -> str:
    return f"{prefix}-{secrets.token_hex(6)}"


class Daemon:
    """Everything ``gcs-planner serve`` runs besides the HTTP server.

    Parameters
    ----------
    settings : DaemonSettings
    init_fn, run_fn : callables, optional
        Planning worker functions (default: the plan pipeline; tests inject stand-ins).
    transport_factory : callable, optional
        Connection string → transport (default: the link layer's ``open_transport``).
    check_endpoints : bool
        Reject start/goal outside the area or too close to an obstacle at once (422).
    """

    def __init__(
        self,
        settings: DaemonSettings,
        *,
        init_fn: Callable[..., Any] | None = None,
        run_fn: Callable[..., dict[str, Any]] | None = None,
        transport_factory: TransportFactory = default_transport_factory,
        check_endpoints: bool = True,
    ) -> None:
        self.settings = settings
        private_dir(settings.data_dir)
        private_dir(settings.plans_dir)
        self.store = Store(settings.data_dir / DB_FILE_NAME)
        self.runner = PlanRunner(
            map_path=settings.map_path, workers=settings.workers, sink=self._on_worker_report,
            init_fn=init_fn, run_fn=run_fn, preset=settings.preset,
        )
        if settings.tlog_dir is not None:
            private_dir(settings.tlog_dir)
        self.vehicles = VehicleManager(
            settings.connections, tlog_dir=settings.tlog_dir, signing_key=settings.signing_key,
            heartbeat_period_s=settings.heartbeat_period_s, link_timeout_s=settings.link_timeout_s,
            transport_factory=transport_factory, on_event=self._on_vehicle_event,
            system_ids=settings.vehicle_system_ids or None,
        )
        self._uploads = cf.ThreadPoolExecutor(max_workers=4, thread_name_prefix="upload")
        self._futures: dict[str, cf.Future] = {}
        self._resubmits: dict[str, int] = {}
        self._futures_lock = threading.Lock()
        self._stopping = threading.Event()
        self._plan_listeners: list[Callable[[PlanRecord], None]] = []
        #: system id → the job running on that vehicle (a newer upload supersedes its flight)
        self._active_jobs: dict[int, Any] = {}
        self.inbox = None
        self.started_s: float | None = None
        self.checker = None
        self.check_endpoints = check_endpoints

    # --------------------------------------------------------------- life cycle
    def start(self) -> None:
        queued_plans, queued_uploads = self.store.recover()
        self.event("daemon.start", data={"resume_plans": len(queued_plans),
                                         "resume_uploads": len(queued_uploads),
                                         "data_dir": str(self.settings.data_dir)})
        self.runner.start()
        self.runner.warm_up()
        if self.check_endpoints:
            from gcs_planner.service.daemon.checks import load_checker

            self.checker = load_checker(str(self.settings.map_path), self.settings.preset)
        self.vehicles.start(known_missions=self._known_missions())
        for rec in queued_plans:
            self._submit(rec.id, rec.request)
        for up in queued_uploads:
            self._uploads.submit(self._run_upload, up.id)
        if self.settings.inbox_dir is not None:
            from gcs_planner.service.daemon.inbox import InboxWatcher

            self.inbox = InboxWatcher(self, self.settings.inbox_dir,
                                      poll_s=self.settings.inbox_poll_s)
            self.inbox.start()
        self.started_s = time.time()

    def _known_missions(self) -> dict[int, tuple[int, str]]:
        """Per vehicle, the last verified mission upload in the store: (items, plan id)."""
        known: dict[int, tuple[int, str]] = {}
        for up in self.store.list_uploads(state=UploadState.DONE):  # oldest first
            mission = (up.result or {}).get("mission")
            if mission and mission.get("count"):
                known[int(up.request["system_id"])] = (int(mission["count"]), up.plan_id)
        return known

    @property
    def stopping(self) -> bool:
        """True once :meth:`stop` began (a followed flight detaches)."""
        return self._stopping.is_set()

    def stop(self) -> None:
        """Graceful stop: no new work; queued plans stay queued (resumed on the next start)."""
        if self._stopping.is_set():
            return
        self._stopping.set()
        self.event("daemon.stopping")
        if self.inbox is not None:
            self.inbox.stop()
        self.runner.shutdown(cancel_pending=True)
        self._uploads.shutdown(wait=True, cancel_futures=True)
        self.vehicles.stop()
        self.event("daemon.stopped")
        self.store.close()

    # ------------------------------------------------------------------ events
    def event(self, kind: str, *, plan_id=None, upload_id=None, system_id=None, data=None,
              store: bool = True, level: int = logging.INFO) -> None:
        if store:
            self.store.add_event(kind, plan_id=plan_id, upload_id=upload_id, system_id=system_id,
                                 data=data)
        self._log(kind, plan_id=plan_id, upload_id=upload_id, system_id=system_id, data=data,
                  level=level)

    def _log(self, kind, *, plan_id=None, upload_id=None, system_id=None, data=None,
             level=logging.INFO) -> None:
        extra = {"event": kind}
        for key, value in (("plan_id", plan_id), ("upload_id", upload_id),
                           ("system_id", system_id)):
            if value is not None:
                extra[key] = value
        if data:
            extra["data"] = data
        events_log.log(level, kind, extra={"fields": extra})

    def _on_vehicle_event(self, kind: str, **data: Any) -> None:
        system_id = data.pop("system_id", None)
        level = logging.WARNING if kind in ("link.lost", "link.open_failed") else logging.INFO
        # a link that cannot open retries every few seconds: log it, do not fill the store
        self.event(kind, system_id=system_id, data=data, store=kind != "link.open_failed",
                   level=level)

    # ------------------------------------------------------------------- plans
    def submit_plan(self, request: dict[str, Any], *, source: str = "api") -> PlanRecord:
        """Store a validated, normalised request as queued and hand it to the pool."""
        if self._stopping.is_set():
            raise Conflict("daemon is shutting down")
        if self.checker is not None:
            problems = self.checker.problems(request)
            if problems:
                raise RequestRejected([(p.field, p.message) for p in problems])
        plan_id = new_id("p")
        rec = self.store.insert_plan(plan_id, request, source=source)
        self._log("plan.queued", plan_id=plan_id, data={"source": source,
                                                        "method": request.get("method")})
        self._submit(plan_id, request)
        return rec

    def plan_dir(self, plan_id: str) -> Path:
        return self.settings.plans_dir / plan_id

    def _submit(self, plan_id: str, request: dict[str, Any]) -> None:
        future = self.runner.submit(plan_id, request, self.plan_dir(plan_id))
        with self._futures_lock:
            self._futures[plan_id] = future
        future.add_done_callback(lambda f, pid=plan_id: self._on_plan_done(pid, f))

    def _on_worker_report(self, plan_id: str, kind: str, payload: dict[str, Any]) -> None:
        if kind == "started":
            if self.store.set_plan_state(plan_id, PlanState.PLANNING,
                                         only_if=frozenset({PlanState.QUEUED})):
                self._log("plan.planning", plan_id=plan_id, data=payload)
        else:
            self.store.set_plan_progress(plan_id, payload)  # dropped once the plan has ended

    def _on_plan_done(self, plan_id: str, future: cf.Future) -> None:
        with self._futures_lock:
            self._futures.pop(plan_id, None)
        if future.cancelled():
            return  # shutdown: it stays queued and resumes on the next start
        exc = future.exception()
        if exc is not None:
            if isinstance(exc, cf.process.BrokenProcessPool) and not self._stopping.is_set():
                self.runner.renew_if_broken(exc)
                rec = self.store.get_plan(plan_id)
                tries = self._resubmits.get(plan_id, 0)
                if rec is not None and rec.state is PlanState.QUEUED and tries < 2:
                    self._resubmits[plan_id] = tries + 1
                    self._submit(plan_id, rec.request)  # never started: try again
                    return
                error = "the planning process died"
            elif self._stopping.is_set():
                return  # the store says planning; the next start marks it interrupted
            else:
                error = f"{type(exc).__name__}: {exc}"
            self.store.set_plan_state(plan_id, PlanState.FAILED, status="failed", verified=False,
                                      error=error)
            self._log("plan.failed", plan_id=plan_id, data={"error": error},
                      level=logging.WARNING)
            self._notify(plan_id)
            return
        result = future.result()
        # the worker's "started" report may still be in flight: keep the history complete
        if self.store.set_plan_state(plan_id, PlanState.PLANNING,
                                     only_if=frozenset({PlanState.QUEUED})):
            self._log("plan.planning", plan_id=plan_id)
        status = str(result.get("status", "failed"))
        plan_json, bundle = self._read_plan(plan_id, result.get("plan_json"))
        files = [str(f) for f in result.get("files") or []]
        # the one rule, from what is on disk (what an upload will send)
        verified = bool(result.get("verified")) and bundle is not None and bundle.uploadable()
        if status == "failed" or result.get("error_type"):
            state = PlanState.FAILED
        else:
            state = PlanState.DONE
        final = result.get("progress")  # the queue's reports can trail the result
        self.store.set_plan_state(plan_id, state, status=status, verified=verified,
                                  plan_json=plan_json, files=files, error=result.get("error"),
                                  progress=final if isinstance(final, dict) else None)
        self._log(f"plan.{state.value}", plan_id=plan_id,
                  data={"status": status, "verified": verified, "error": result.get("error")},
                  level=logging.INFO if state is PlanState.DONE else logging.WARNING)
        if (state is PlanState.DONE and verified
                and self.settings.auto_upload_system_id is not None and not self._stopping.is_set()):
            try:
                self.request_upload(plan_id, {"system_id": self.settings.auto_upload_system_id,
                                              "mode": "mission", "fence": True, "start": False},
                                    source="auto")
            except PlannerError as exc:
                self.event("upload.auto_skipped", plan_id=plan_id, data={"error": str(exc)},
                           level=logging.WARNING)
        elif state is PlanState.DONE and self.settings.auto_upload_system_id is not None:
            self.event("upload.auto_skipped", plan_id=plan_id,
                       data={"reason": f"plan not verified (status {status})"})
        self._notify(plan_id)

    def _read_plan(self, plan_id: str, fallback: Any):
        """``(plan.json document, bundle)`` of a finished plan (None, None when unreadable)."""
        from gcs_planner.plan import read_bundle, read_plan_document

        try:
            doc = read_plan_document(self.plan_dir(plan_id))
            bundle = read_bundle(self.plan_dir(plan_id), summary_only=True)
        except PlanFileError as exc:
            log.warning("plan %s: %s", plan_id, exc)
            return (None if fallback is None else _jsonable(fallback)), None
        return doc, bundle

    def add_plan_listener(self, fn: Callable[[PlanRecord], None]) -> None:
        self._plan_listeners.append(fn)

    def _notify(self, plan_id: str) -> None:
        rec = self.store.get_plan(plan_id)
        if rec is None:
            return
        for fn in list(self._plan_listeners):
            try:
                fn(rec)
            except Exception:  # a listener (the inbox) must not break plan completion
                log.exception("plan listener failed for %s", plan_id)

    def plan_view(self, rec: PlanRecord) -> dict[str, Any]:
        """The API's view of a plan."""
        return {
            "id": rec.id,
            "state": rec.state.value,
            "source": rec.source,
            "created_s": rec.created_s,
            "updated_s": rec.updated_s,
            "request": rec.request,
            "progress": rec.progress,
            "status": rec.status,
            "verified": rec.verified,
            "error": rec.error,
            "files": rec.files,
            "plan": rec.plan_json,
            "uploads": [u.id for u in self.store.list_uploads(plan_id=rec.id)],
        }

    def plan_file(self, plan_id: str, name: str) -> Path:
        """The path of one output file of a finished plan; ``NotFound`` for anything else."""
        rec = self.store.get_plan(plan_id)
        if rec is None:
            raise NotFound(f"plan {plan_id}: no such plan")
        base = self.plan_dir(plan_id).resolve()
        shown = name if len(name) <= 64 else name[:61] + "..."
        if (not name or len(name.encode("utf-8", "replace")) > 255 or name in (".", "..")
                or "/" in name or "\\" in name or "\x00" in name):
            raise NotFound(f"plan {plan_id}: no file {shown!r}")
        path = (base / name).resolve()
        try:
            is_file = path.is_file()
        except OSError:
            is_file = False
        if path.parent != base or not is_file:
            raise NotFound(f"plan {plan_id}: no file {shown!r}")
        return path

    # ----------------------------------------------------------------- uploads
    def request_upload(self, plan_id: str, body: dict[str, Any], *, source: str = "api"
                       ) -> UploadRecord:
        """Queue an upload of a finished, verified plan to one vehicle."""
        if self._stopping.is_set():
            raise Conflict("daemon is shutting down")
        rec = self.store.get_plan(plan_id)
        if rec is None:
            raise NotFound(f"plan {plan_id}: no such plan")
        if rec.state is not PlanState.DONE:
            raise Conflict(f"plan {plan_id} is {rec.state.value}; only a done plan is uploaded")
        if not rec.verified:
            raise Conflict(f"plan {plan_id} is not verified (status {rec.status}); "
                           f"unverified plans are never uploaded")
        running = self._active_jobs.get(int(body["system_id"]))
        if running is not None and running.flying and not body.get("start"):
            raise Conflict(f"vehicle {body['system_id']} is flying upload {running.up.id}: "
                           "replacing the mission it flies without starting it is refused; "
                           "send start: true (the start flow switches it to the new mission)")
        upload_id = new_id("u")
        up = self.store.insert_upload(upload_id, plan_id, body, source=source)
        self._log("upload.queued", plan_id=plan_id, upload_id=upload_id,
                  system_id=body.get("system_id"), data={"source": source})
        if running is not None:  # stop following the old flight; the new job takes the vehicle
            running.supersede(upload_id)
        self._uploads.submit(self._run_upload, upload_id)
        return up

    def _run_upload(self, upload_id: str) -> None:
        """One upload job (:class:`~gcs_planner.service.daemon.flights.VehicleJob`): upload,
        and with ``start`` pre-flight checks, start and the watched flight to its end."""
        from gcs_planner.service.daemon.flights import FlightDetached, VehicleJob

        up = self.store.get_upload(upload_id)
        if up is None or up.state is not UploadState.QUEUED:
            return
        sysid = int(up.request["system_id"])
        ids = {"plan_id": up.plan_id, "upload_id": upload_id, "system_id": sysid}
        with self.vehicles.job_lock(sysid):
            if self._stopping.is_set():
                return
            self.store.set_upload_state(upload_id, UploadState.UPLOADING)
            self._log("upload.uploading", **ids)
            job = self._active_jobs[sysid] = VehicleJob(self, up)
            try:
                result = job.run()
            except FlightDetached as exc:
                self.store.set_upload_state(upload_id, UploadState.INTERRUPTED,
                                            result=job.result, error=str(exc))
                self._log("upload.interrupted", **ids, data={"error": str(exc)},
                          level=logging.WARNING)
                return
            except (PlannerError, OSError) as exc:
                kind = ("flight aborted by the watch" if isinstance(exc, FlightAborted) else
                        "pre-flight checks refused" if isinstance(exc, PreflightFailed) else
                        type(exc).__name__)
                self.store.set_upload_state(upload_id, UploadState.FAILED, result=job.result,
                                            error=f"{kind}: {exc}")
                self._log("upload.failed", **ids, data={"error": str(exc)},
                          level=logging.WARNING)
                return
            finally:
                self._active_jobs.pop(sysid, None)
            self.store.set_upload_state(upload_id, UploadState.DONE, result=result)
            self._log("upload.done", **ids, data={k: v for k, v in result.items()
                                                   if k not in ("watch", "preflight")})

    def upload_view(self, up: UploadRecord) -> dict[str, Any]:
        return {
            "id": up.id,
            "plan_id": up.plan_id,
            "state": up.state.value,
            "source": up.source,
            "created_s": up.created_s,
            "updated_s": up.updated_s,
            "request": up.request,
            "progress": up.progress,
            "result": up.result,
            "verified": bool(up.result and up.result.get("verified")),
            "error": up.error,
        }
