"""Cooperative checkpoints inside the core's long loops (map parsing, obstacles, mesh, seed
search, exact reference).

The core never reads a clock: its loops call :func:`checkpoint` every so often, which calls
whatever checker the shell installed with :func:`installed` (the plan pipeline installs a
stage's time budget and its progress line: :mod:`gcs_planner.service.stages`).  With no checker
installed a checkpoint does nothing.  A checker stops a stage by raising (a
:class:`~gcs_planner.errors.StageBudgetExceeded`); the loops hold no state that such an
exception could leave half-updated for a later caller.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from contextvars import ContextVar

#: checker(what): called at each checkpoint with a short label of the loop
Checker = Callable[[str], None]

_CHECKER: ContextVar[Checker | None] = ContextVar("gcs_planner_checker", default=None)


def checkpoint(what: str = "") -> None:
    """Let the installed checker (if any) look at the time; it may raise to stop the stage."""
    checker = _CHECKER.get()
    if checker is not None:
        checker(what)


@contextmanager
def installed(checker: Checker | None) -> Iterator[None]:
    """Install ``checker`` for the checkpoints run inside the ``with`` block (this context)."""
    token = _CHECKER.set(checker)
    try:
        yield
    finally:
        _CHECKER.reset(token)
