"""Planning off the event loop: a process pool whose workers load the plan context once.

Each worker process runs an initializer that loads the map and builds the navigation mesh once
(``init_fn(map_path, preset)`` → a context object), then serves plan jobs with
``run_fn(context, request, out_dir, progress)`` → a result dict ``{status, verified, plan_json,
files}``.  The defaults use :mod:`gcs_planner.service.pipeline`; tests inject stand-ins (they must
be importable top-level functions, as the pool uses the ``spawn`` start method — forking a
process that runs threads and an event loop is unsafe).

Workers run at a lower CPU priority (:data:`WORKER_NICE`): planning is batch work, while the
daemon's own process answers the API and serves the vehicle links (heartbeats, the flight watch,
offboard setpoints), which must keep their time slices on a busy machine.

Workers report ``started``/``progress`` through a multiprocessing queue that a reader thread in
the daemon drains.  A watchdog thread in each worker exits it when the daemon dies (``kill -9``),
so no planning process outlives its daemon.
"""

from __future__ import annotations

import concurrent.futures as cf
import dataclasses
import logging
import math
import multiprocessing as mp
import os
import queue
import threading
import time
import traceback
from collections.abc import Callable
from enum import Enum
from pathlib import Path
from typing import Any

log = logging.getLogger(__name__)

ProgressSink = Callable[[str, str, dict[str, Any]], None]
"""``sink(plan_id, kind, payload)``: kind is ``"started"`` or ``"progress"``."""

# ----------------------------------------------------------------------------- worker side
_WORKER: dict[str, Any] = {}

#: ``nice`` increment of each planning worker (0 leaves them at the daemon's priority).
WORKER_NICE = 10


def _watch_parent(parent_pid: int) -> None:
    while True:
        if os.getppid() != parent_pid:
            os._exit(3)
        time.sleep(0.5)


def _init_worker(init_fn, map_path: str, preset: str | None, progress_q, parent_pid: int) -> None:
    import signal

    from gcs_planner.service.daemon.jsonlog import configure_json_logging

    # Ctrl-C in a terminal reaches the whole process group: the daemon decides what stops
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if WORKER_NICE:
        try:
            os.nice(WORKER_NICE)
        except OSError as exc:  # not permitted here: plan at the daemon's priority
            logging.getLogger(__name__).warning("planning worker priority unchanged: %s", exc)
    threading.Thread(target=_watch_parent, args=(parent_pid,), daemon=True).start()
    configure_json_logging(logging.WARNING)
    _WORKER["progress_q"] = progress_q
    try:
        _WORKER["context"] = init_fn(map_path, preset)
    except Exception as exc:  # reported by every job instead of breaking the pool in a loop
        _WORKER["init_error"] = f"plan context could not be loaded: {type(exc).__name__}: {exc}"
        logging.getLogger(__name__).error("%s", _WORKER["init_error"])


def _jsonable(value: Any, depth: int = 0) -> Any:
    if depth > 3:
        return str(value)
    if value is None or isinstance(value, bool | int | str):
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Enum):
        return value.value
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        value = {f.name: getattr(value, f.name) for f in dataclasses.fields(value)}
    if isinstance(value, dict):
        return {str(k): _jsonable(v, depth + 1) for k, v in value.items()}
    if isinstance(value, list | tuple) and len(value) <= 20:
        return [_jsonable(v, depth + 1) for v in value]
    if hasattr(value, "item") and callable(value.item):  # numpy scalar
        try:
            return _jsonable(value.item(), depth + 1)
        except (TypeError, ValueError):
            pass
    return str(value)


def progress_payload(value: Any) -> dict[str, Any]:
    """Whatever the pipeline reports as progress, as a small JSON object."""
    out = _jsonable(value)
    return out if isinstance(out, dict) else {"message": out}


def _run_job(run_fn, plan_id: str, request: dict[str, Any], out_dir: str) -> dict[str, Any]:
    q = _WORKER["progress_q"]
    q.put((plan_id, "started", {"pid": os.getpid()}))
    last = [0.0]
    final: list[dict[str, Any] | None] = [None]   # the last report, throttled or not

    def progress(value: Any) -> None:
        final[0] = payload = progress_payload(value)
        now = time.monotonic()
        if now - last[0] >= 0.2:
            last[0] = now
            q.put((plan_id, "progress", payload))

    def with_progress(result: dict[str, Any]) -> dict[str, Any]:
        # the queue's reports can trail the result: the result carries the final one
        return {**result, "progress": final[0]} if final[0] is not None else result

    Path(out_dir).mkdir(parents=True, exist_ok=True)
    if "init_error" in _WORKER:
        return {"status": "failed", "verified": False, "plan_json": None, "files": [],
                "error": _WORKER["init_error"], "error_type": "ContextError", "exit_code": 2}
    try:
        return with_progress(run_fn(_WORKER["context"], request, Path(out_dir), progress))
    except Exception as exc:  # the worker turns every failure into a result the daemon stores
        if not _is_planner_error(exc):
            log.error("plan %s crashed: %s", plan_id, traceback.format_exc())
        return with_progress({
            "status": "failed",
            "verified": False,
            "plan_json": None,
            "files": [],
            "error": f"{type(exc).__name__}: {exc}",
            "error_type": type(exc).__name__,
            "exit_code": getattr(exc, "exit_code", 1),
        })


def _noop() -> int:
    return os.getpid()


def _is_planner_error(exc: BaseException) -> bool:
    from gcs_planner.errors import PlannerError

    return isinstance(exc, PlannerError)


# ----------------------------------------------------------------------------- daemon side
class PlanRunner:
    """A process pool of planning workers sharing one loaded plan context each.

    Parameters
    ----------
    map_path : Path
        The city map every worker loads once.
    workers : int
        Number of planning processes.
    sink : ProgressSink
        Receives ``started`` and ``progress`` reports (called from a reader thread).
    init_fn, run_fn : callables
        Worker initializer and job function (see module docstring).
    preset : str, optional
        Passed to ``init_fn`` (area, origin and cap of a preset).
    """

    def __init__(
        self,
        *,
        map_path: Path,
        workers: int,
        sink: ProgressSink,
        init_fn: Callable[..., Any] | None = None,
        run_fn: Callable[..., dict[str, Any]] | None = None,
        preset: str | None = None,
    ) -> None:
        from gcs_planner.service.daemon import planwork

        self._map_path = str(map_path)
        self._workers = workers
        self._sink = sink
        self._init_fn = init_fn or planwork.load_context
        self._run_fn = run_fn or planwork.run_request
        self._preset = preset
        self._ctx = mp.get_context("spawn")
        self._queue = self._ctx.Queue()
        self._lock = threading.Lock()
        self._pool: cf.ProcessPoolExecutor | None = None
        self._stop = threading.Event()
        self._reader = threading.Thread(target=self._read_progress, name="plan-progress", daemon=True)

    def start(self) -> None:
        self._pool = self._new_pool()
        self._reader.start()

    def _new_pool(self) -> cf.ProcessPoolExecutor:
        return cf.ProcessPoolExecutor(
            max_workers=self._workers,
            mp_context=self._ctx,
            initializer=_init_worker,
            initargs=(self._init_fn, self._map_path, self._preset, self._queue, os.getpid()),
        )

    def warm_up(self) -> list[cf.Future]:
        """Start every worker now (each loads the map and builds the mesh in its initializer),
        so the first requests do not pay for it."""
        with self._lock:
            assert self._pool is not None
            return [self._pool.submit(_noop) for _ in range(self._workers)]

    def submit(self, plan_id: str, request: dict[str, Any], out_dir: Path) -> cf.Future:
        """Queue a plan job; the future's result is the worker's result dict."""
        with self._lock:
            if self._pool is None:
                raise RuntimeError("PlanRunner is not started")
            try:
                return self._pool.submit(_run_job, self._run_fn, plan_id, request, str(out_dir))
            except cf.process.BrokenProcessPool:
                log.warning("planning pool broken; starting a new one")
                self._pool = self._new_pool()
                return self._pool.submit(_run_job, self._run_fn, plan_id, request, str(out_dir))

    def renew_if_broken(self, pool_error: BaseException) -> None:
        """Replace the pool after a worker died (called when a future failed that way)."""
        if isinstance(pool_error, cf.process.BrokenProcessPool):
            with self._lock:
                old, self._pool = self._pool, self._new_pool()
            if old is not None:
                old.shutdown(wait=False, cancel_futures=True)

    def _read_progress(self) -> None:
        while not self._stop.is_set():
            try:
                plan_id, kind, payload = self._queue.get(timeout=0.3)
            except queue.Empty:
                continue
            except (EOFError, OSError, ValueError):
                return
            try:
                self._sink(plan_id, kind, payload)
            except Exception:  # a bad progress report must not stop the reader
                log.exception("progress sink failed for plan %s", plan_id)

    def shutdown(self, *, cancel_pending: bool = True) -> None:
        """Stop accepting jobs; cancel queued ones; wait for running ones to end."""
        with self._lock:
            pool, self._pool = self._pool, None
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=cancel_pending)
        self._stop.set()
        if self._reader.is_alive():
            self._reader.join(timeout=2.0)
        self._queue.close()
        self._queue.join_thread()
