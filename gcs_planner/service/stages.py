"""Per-stage time budgets of ``plan`` ("no step without a bound", issue 12).

Every stage of the pipeline (``load`` map and obstacles, ``mesh``, ``seed``, ``optimal``,
``bounds``, ``outputs``) runs inside :meth:`StageClock.stage`.  The clock (the shell's; the core
never reads one) is looked at in the core's loops through :mod:`gcs_planner.checkpoints`:

* past the stage's budget, the stage stops with :class:`~gcs_planner.errors.StageBudgetExceeded`
  naming the stage, the time it ran and its budget (and how to raise it);
* a stage running over :data:`PROGRESS_AFTER_S` reports a progress line every second, so no
  stage is silent for long.

The budgets are generous multiples of the measured times (bench/realmap.py: the whole plan of
the shared City of Chicago file takes under a second) so that a loaded machine does not trip
them, and small enough that nothing runs for minutes unannounced.  ``plan.json`` records each
stage's time, budget and status (``stages``).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field

from gcs_planner.checkpoints import installed
from gcs_planner.errors import ConfigError, StageBudgetExceeded

#: The stages of a plan, in order, with their default budgets (s).
DEFAULT_STAGE_BUDGETS_S: Mapping[str, float] = {
    "load": 120.0,     # reading the map, heights, obstacles above the cap, the area
    "mesh": 120.0,     # the navigation mesh (constrained triangulation, clearance refinement)
    "seed": 30.0,      # channel search and funnel
    "optimal": 300.0,  # the optimal-control solve (all mesh passes, every blended candidate)
    "bounds": 60.0,    # exact references near the route and the corridor bound (never fatal)
    "outputs": 120.0,  # mission, fence, plan files (figures are drawn apart)
}
STAGES = tuple(DEFAULT_STAGE_BUDGETS_S)
#: A stage running longer than this reports progress once a second.
PROGRESS_AFTER_S = 1.0


def _perf_counter() -> float:
    """The stage clock (``time.perf_counter``, looked up at each call)."""
    return time.perf_counter()


def parse_stage_budgets(items, flag: str = "--stage-budget") -> tuple[tuple[str, float], ...]:
    """``["mesh=300", "seed=5s"]`` → ``(("mesh", 300.0), ("seed", 5.0))``.

    Raises
    ------
    ConfigError
        An unknown stage, or a budget that is not a positive number of seconds.
    """
    out = []
    for text in items or ():
        name, sep, value = str(text).partition("=")
        name = name.strip().lower()
        if not sep or name not in DEFAULT_STAGE_BUDGETS_S:
            raise ConfigError(f"{flag}: expected STAGE=SECONDS with STAGE one of "
                              f"{', '.join(STAGES)}, got {text!r}")
        value = value.strip().removesuffix("s").strip()
        try:
            seconds = float(value)
        except ValueError:
            seconds = float("nan")
        if not (0.0 < seconds <= 86_400.0):
            raise ConfigError(f"{flag}: {name}: expected seconds within (0, 86400], "
                              f"got {text!r}")
        out.append((name, seconds))
    return tuple(out)


@dataclass
class StageClock:
    """Times the stages of one plan against their budgets; reports progress of long stages.

    Parameters
    ----------
    budgets_s : mapping
        Overrides of :data:`DEFAULT_STAGE_BUDGETS_S` (stage → seconds).
    progress : callable, optional
        ``progress(stage, fraction, message)`` as the pipeline reports it.
    clock : callable
        Seconds, monotonic (injected: tests drive a fake clock).
    """

    budgets_s: Mapping[str, float] = field(default_factory=dict)
    progress: Callable[[str, float, str], None] | None = None
    clock: Callable[[], float] = field(default_factory=lambda: _perf_counter)
    #: stage → {"time_s", "budget_s", "status"} of the stages run so far
    record: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        unknown = set(self.budgets_s) - set(DEFAULT_STAGE_BUDGETS_S)
        if unknown:
            raise ConfigError(f"stage budgets: unknown stage(s) {sorted(unknown)}; stages are "
                              f"{', '.join(STAGES)}")
        self.budgets_s = {**DEFAULT_STAGE_BUDGETS_S, **dict(self.budgets_s)}

    def budget_s(self, stage: str) -> float:
        return float(self.budgets_s[stage])

    def elapsed_s(self, stage: str) -> float | None:
        rec = self.record.get(stage)
        return None if rec is None else rec["time_s"]

    @contextmanager
    def stage(self, name: str, fraction: float = 0.0, what: str = "",
              *, fatal: bool = True) -> Iterator[None]:
        """Run the ``with`` block as stage ``name``: checkpoints inside it raise
        :class:`StageBudgetExceeded` past the budget; the stage's time is recorded (also when
        it raised).  With ``fatal=False`` an overrun found only at the end is recorded as
        ``exceeded`` without raising (the caller reports it: a stage whose result is kept)."""
        budget = self.budget_s(name)
        t0 = self.clock()
        last = [t0]

        def check(where: str) -> None:
            now = self.clock()
            if now - t0 > budget:
                raise self._exceeded(name, now - t0, budget, where)
            if self.progress is not None and now - t0 >= PROGRESS_AFTER_S \
                    and now - last[0] >= 1.0:
                last[0] = now
                self.progress(name, fraction, f"{what or name}: {now - t0:.1f} s of its "
                              f"{budget:.0f} s budget" + (f" ({where})" if where else ""))

        status = "ok"
        try:
            with installed(check):
                yield
        except StageBudgetExceeded:
            status = "exceeded"
            raise
        except BaseException:
            status = "failed"
            raise
        finally:
            dt = self.clock() - t0
            if status == "ok" and dt > budget:
                status = "exceeded"
            self.record[name] = {"time_s": round(dt, 6), "budget_s": budget, "status": status}
        if status == "exceeded" and fatal:
            raise self._exceeded(name, dt, budget, "")

    def check_now(self, name: str) -> None:
        """Raise now when stage ``name`` (recorded) went over its budget."""
        rec = self.record.get(name)
        if rec is not None and rec["status"] == "exceeded":
            raise self._exceeded(name, rec["time_s"], rec["budget_s"], "")

    @staticmethod
    def _exceeded(name: str, ran_s: float, budget_s: float, where: str) -> StageBudgetExceeded:
        return StageBudgetExceeded(
            f"stage {name!r} exceeded its time budget of {budget_s:g} s (stopped after "
            f"{ran_s:.1f} s{', in ' + where if where else ''}); plan a smaller --area, or raise "
            f"the budget with --stage-budget {name}=SECONDS",
            stage=name, ran_s=ran_s, budget_s=budget_s)
