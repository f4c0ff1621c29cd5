"""Work taken off a command's critical path: run a callable in a detached process.

``plan`` renders ``plan.png`` / ``states.png`` this way by default: the command returns as soon as
``plan.json`` and the mission files are written, and the figures land a moment later (each
written to a temporary name and renamed, so a reader never sees half a PNG).

The process is a double fork (the grandchild is re-parented to init, so no zombie is left in a
long-running caller) in a new session with stdin/stdout/stderr on /dev/null (a caller that reads
the command's output through a pipe is not kept waiting for the figures).  Forking is only done
where it is safe: a fork start method and a single thread (another thread might hold a lock the
child would need); otherwise :func:`run_detached` returns False and the caller runs the work itself.
"""

from __future__ import annotations

import logging
import os
import threading
from collections.abc import Callable

log = logging.getLogger(__name__)


def can_detach() -> bool:
    """Forking is available and safe here (POSIX, one thread)."""
    return hasattr(os, "fork") and threading.active_count() == 1


def run_detached(work: Callable[[], None]) -> int | None:
    """Run ``work()`` in a detached grandchild process; returns its pid, or None when forking is
    not safe here (then nothing was started).  Errors in ``work`` are logged to nowhere: the
    caller must make the work's outcome visible in its files."""
    if not can_detach():
        return None
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # child
        try:
            os.close(r)
            os.setsid()
            grand = os.fork()
            if grand != 0:
                os.write(w, str(grand).encode())
                os._exit(0)
            os.close(w)
            null = os.open(os.devnull, os.O_RDWR)
            for fd in (0, 1, 2):
                os.dup2(null, fd)
            try:
                work()
            finally:
                os._exit(0)
        except BaseException:  # noqa: BLE001 - never return into the caller's stack from a fork
            os._exit(1)
    os.close(w)
    data = b""
    while True:
        chunk = os.read(r, 64)
        if not chunk:
            break
        data += chunk
    os.close(r)
    os.waitpid(pid, 0)
    try:
        return int(data.decode())
    except ValueError:
        log.warning("background process did not start")
        return None
