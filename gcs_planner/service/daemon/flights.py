"""One upload job of the daemon on one vehicle: the same flow as ``gcs-planner upload`` / ``fly``.

A :class:`VehicleJob` takes a :class:`~gcs_planner.link.session.VehicleSession` over the
vehicle's shared link (:meth:`gcs_planner.link.fleet.VehicleManager.session_for`) and runs the
link layer's code, nothing of its own:

1. the plan directory read with :func:`~gcs_planner.link.plan_source.load_plan` (an unverified
   plan is refused there too);
2. with ``start``: the flight watch's settings (:func:`~gcs_planner.link.watch.watch_settings`;
   a plan it cannot watch is refused before anything is sent), then the pre-flight checks
   (:func:`~gcs_planner.link.preflight.run_preflight`): a failure refuses the job with one line
   per failed check unless the request says ``force`` (then logged as a warning event);
3. the verified upload (:meth:`VehicleSession.upload`);
4. with ``start``: the start flow per firmware (:meth:`VehicleSession.fly_mission`, its steps
   stored as ``flight.step`` events) and the flight followed to its end under the
   :class:`~gcs_planner.link.watch.FlightWatch`, every watch event stored as a ``watch.<kind>``
   event of the job (the page's event stream shows them as they happen) and the summary in the
   job's result; offboard streams the trajectory under the same watch.

A breach makes the watch command its action and the job fail with the reason (never "done").
When the daemon stops while following a flight, or a newer job for the same vehicle is queued
(issue 13 item 6: the new job's start flow switches the busy vehicle to its mission or refuses
with the reason), the job ends ``interrupted`` and says why (:class:`FlightDetached`).
"""

from __future__ import annotations

import logging
from typing import Any

from gcs_planner.errors import LinkError

log = logging.getLogger(__name__)

#: no mission progress for this long (s) ends the follow with an error (the watch guards safety)
STALL_TIMEOUT_S = 300.0


class FlightDetached(LinkError):
    """The daemon stopped while following a flight; the vehicle flies on unwatched."""


def upload_json(res: Any) -> dict[str, Any]:
    """A :class:`~gcs_planner.link.mission_client.UploadResult` as the API shows it."""
    return {"count": int(res.count), "verified": bool(res.verified),
            "retries": int(res.retries), "legacy_requests": bool(res.legacy_requests),
            "duration_s": round(float(getattr(res, "duration_s", 0.0) or 0.0), 3)}


class VehicleJob:
    """The flow of one upload job (module docstring); ``result`` holds what is known so far,
    also when :meth:`run` raises (the daemon stores it with the failure)."""

    def __init__(self, daemon: Any, up: Any) -> None:
        self.daemon = daemon
        self.up = up
        req = up.request
        self.system_id = int(req["system_id"])
        self.start = bool(req.get("start"))
        self.offboard = req.get("mode") == "offboard"
        self.fence = bool(req.get("fence"))
        self.ids = {"plan_id": up.plan_id, "upload_id": up.id, "system_id": self.system_id}
        self.result: dict[str, Any] = {"system_id": self.system_id, "mode": req.get("mode"),
                                       "verified": False}
        self.watch: Any = None
        self.superseded_by: str | None = None
        #: started and followed (a job without ``start`` for this vehicle is refused meanwhile)
        self.flying = False

    def supersede(self, upload_id: str) -> None:
        """A newer job for this vehicle was queued: stop following this flight."""
        self.superseded_by = upload_id

    # -- reporting --------------------------------------------------------------------------
    def event(self, kind: str, data: dict[str, Any] | None = None, *,
              level: int = logging.INFO) -> None:
        self.daemon.event(kind, **self.ids, data=data, level=level)

    def progress(self, **fields: Any) -> None:
        self.daemon.store.set_upload_progress(self.up.id, fields)

    def state(self, state: Any) -> None:
        self.daemon.store.set_upload_state(self.up.id, state, result=dict(self.result))

    # -- the flow ---------------------------------------------------------------------------
    def run(self) -> dict[str, Any]:
        from gcs_planner.link.plan_source import load_plan

        d = self.daemon
        session = d.vehicles.session_for(self.system_id, wait_s=d.settings.vehicle_wait_s)
        try:
            plan = load_plan(d.plan_dir(self.up.plan_id), firmware=session.firmware,
                             vehicle=session.vehicle)
            settings = self._watch_settings(plan) if self.start else None
            if self.start:
                self._preflight(session, plan)
                if not self.offboard:  # refused before the vehicle's mission is replaced
                    session.check_startable(plan.mission)
            if not self.offboard or (self.fence and plan.has_fence):
                self._upload_plan(session, plan)
            else:
                self.result["verified"] = True  # offboard without a fence: nothing stored
            if self.start:
                from gcs_planner.service.daemon.store import UploadState

                self.state(UploadState.STARTING)
                self._fly(session, plan, settings)
            return self.result
        finally:
            session.close()  # this job's transport; the link stays up

    def _watch_settings(self, plan: Any) -> Any:
        from gcs_planner.link.preflight import plan_profile
        from gcs_planner.link.watch import WatchAction, watch_settings

        return watch_settings(plan, action=WatchAction(self.up.request.get("on_breach", "hold")),
                              link_timeout_s=self.daemon.settings.link_timeout_s,
                              profile=plan_profile(plan))

    def _preflight(self, session: Any, plan: Any) -> None:
        from gcs_planner.link.preflight import plan_profile, run_preflight

        session.adopt_plan(plan)
        report = run_preflight(session, plan, plan_profile(plan), with_fence=self.fence)
        self.result["preflight"] = report.to_json()
        self.event("flight.preflight", report.to_json(),
                   level=logging.INFO if report.ok else logging.WARNING)
        report = report.enforce(force=bool(self.up.request.get("force")))  # PreflightFailed
        if report.forced:
            self.result["preflight"]["forced"] = True
            self.event("flight.preflight_forced",
                       {"failures": [f"{c.name}: {c.message}" for c in report.failures]},
                       level=logging.WARNING)

    def _upload_plan(self, session: Any, plan: Any) -> None:
        def on_progress(name: str, sent: int, total: int) -> None:
            self.progress(stage=name, sent=int(sent), total=int(total))

        results = session.upload(plan, fence=self.fence, verify=True, progress=on_progress)
        for note in session.notes:
            log.info("vehicle %d: %s", self.system_id, note)
        for res in results:
            self.result[res.mission_type.name.lower()] = upload_json(res)
        self.result["verified"] = all(r.verified for r in results)
        if not self.result["verified"]:  # upload_verified raises first; never report it done
            raise LinkError("upload read back differs from the plan (not verified)",
                            endpoint=session.transport.endpoint)
        if not self.offboard:
            from gcs_planner.link.vehicle import mission_ends_rtl

            self.daemon.vehicles.note_mission(self.system_id, len(plan.mission.items),
                                              self.up.plan_id,
                                              ends_rtl=mission_ends_rtl(plan.mission))

    def _fly(self, session: Any, plan: Any, settings: Any) -> None:
        from gcs_planner.errors import FlightAborted
        from gcs_planner.link.start import StartStepKind
        from gcs_planner.link.watch import FlightWatch, WatchEventKind
        from gcs_planner.service.daemon.store import UploadState

        def on_watch(ev: Any) -> None:
            self.event(f"watch.{ev.kind.value}", ev.to_json(),
                       level=logging.INFO if ev.kind is WatchEventKind.MODE_CHANGE
                       else logging.WARNING)

        self.watch = watch = FlightWatch(session, plan, settings, on_event=on_watch)
        self.result["watch_settings"] = watch.describe()
        line = session.set_loiter_radius(watch.settings.hold_radius_m)
        if line:
            self.result.setdefault("notes", []).append(line)
        from gcs_planner.link.watch import apply_link_loss_failsafe, apply_rtl_altitude

        for line, _ in (apply_link_loss_failsafe(session, watch.settings),  # as `fly` does
                        apply_rtl_altitude(session, plan)):
            self.result.setdefault("notes", []).append(line)
        steps: list[str] = self.result.setdefault("start", [])

        def on_step(st: Any) -> None:
            steps.append(st.kind.value)
            self.event("flight.step", {"kind": st.kind.value, "detail": st.detail})
            if st.kind is StartStepKind.STARTED:
                self.flying = True
                self.state(UploadState.FLYING)

        def tick() -> None:
            why = self._detach_reason()
            if why is not None:
                raise FlightDetached(f"{why}; the vehicle flies its mission on, unwatched",
                                     endpoint=session.transport.endpoint)

        try:
            if self.offboard:
                self.flying = True
                self.state(UploadState.FLYING)
                self._fly_offboard(session, plan, watch)
            else:
                n = len(plan.mission.items)

                def on_progress(ev: Any) -> None:
                    s = watch.summary()
                    self.progress(stage="flight", current=ev.current, reached=ev.reached,
                                  total=n, max_cross_track_m=round(s.max_cross_track_m, 2),
                                  min_obstacle_distance_m=_finite(s.min_obstacle_distance_m))

                reached = session.fly_mission(plan.mission, progress=on_progress,
                                              on_step=on_step, watch=watch, tick=tick,
                                              stall_timeout_s=STALL_TIMEOUT_S)
                self.result["reached"] = list(reached)
        except FlightAborted:
            self.result["watch"] = watch.summary().to_json()
            raise
        self.result["watch"] = watch.summary().to_json()

    def _detach_reason(self) -> str | None:
        if self.superseded_by is not None:
            return f"upload {self.superseded_by} to this vehicle takes over"
        if self.daemon.stopping:
            return "the daemon stopped while following the flight"
        return None

    def _fly_offboard(self, session: Any, plan: Any, watch: Any) -> None:
        from gcs_planner.link.vehicle import FlightMode
        from gcs_planner.service.daemon.jobs import _jsonable

        def on_progress(t_s: float, total_s: float) -> None:
            self.progress(stage="offboard", t_s=round(t_s, 2), duration_s=round(total_s, 2))
            why = self._detach_reason()
            if why is not None:  # nobody streams after this: the vehicle is told to hold
                watch.stop()
                session.commander().set_mode(FlightMode.HOLD)
                raise FlightDetached(f"{why}; offboard stream ended, hold commanded",
                                     endpoint=session.transport.endpoint)

        report = session.fly_offboard(plan, time_scale=float(self.up.request.get("time_scale",
                                                                                 1.0)),
                                      progress=on_progress, watch=watch)
        self.result["offboard"] = _jsonable(report)


def _finite(value: float) -> float | None:
    import math

    return round(value, 2) if math.isfinite(value) else None


def preflight_report(daemon: Any, plan_id: str, system_id: int) -> dict[str, Any]:
    """The pre-flight checks the operator page shows before an upload or a flight: the plan's
    own state, then :func:`~gcs_planner.link.preflight.run_preflight` against the vehicle (the
    same checks ``fly`` and a started job run).  A plan that may not be uploaded or a vehicle
    that is not heard is a failed check, not an error, so the page lists every reason."""
    from gcs_planner.errors import PlannerError
    from gcs_planner.link.plan_source import load_plan
    from gcs_planner.link.preflight import (
        CheckStatus,
        PreflightCheck,
        PreflightReport,
        plan_profile,
        run_preflight,
    )

    def failed(name: str, message: str) -> dict[str, Any]:
        report = PreflightReport((PreflightCheck(name, CheckStatus.FAILED, message),))
        return {"plan_id": plan_id, "system_id": system_id, **report.to_json()}

    rec = daemon.store.get_plan(plan_id)
    if rec is None or rec.state.value != "done":
        return failed("plan", f"plan {plan_id} is {rec.state.value if rec else 'unknown'}; "
                              "only a finished plan is flown")
    try:
        session = daemon.vehicles.session_for(system_id)
    except LinkError as exc:
        return failed("vehicle", str(exc))
    try:
        try:
            plan = load_plan(daemon.plan_dir(plan_id), firmware=session.firmware,
                             vehicle=session.vehicle)
        except PlannerError as exc:  # unverified (never uploaded) or unreadable files
            return failed("plan", str(exc))
        session.adopt_plan(plan)
        report = run_preflight(session, plan, plan_profile(plan), with_fence=True, wait_s=4.0)
    finally:
        session.close()
    return {"plan_id": plan_id, "system_id": system_id, **report.to_json()}
