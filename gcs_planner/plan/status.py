"""The plan's closed sets that the CLI and the request need without the numerical stack:
:class:`PlanStatus` and :class:`Method` (light to import: ``plan -h`` loads this, not casadi)."""

from __future__ import annotations

from gcs_planner.enums import ParseableEnum


class PlanStatus(ParseableEnum):
    """``ok``: the plan's trajectory is the one asked for and is flyable as a mission;
    ``seed-only``: the optimal solve failed or did not verify, only the seed is there;
    ``failed``: nothing usable (the seed cannot be made a flyable mission, or planning failed)."""

    OK = "ok"
    SEED_ONLY = "seed-only"
    FAILED = "failed"


class Method(ParseableEnum):
    """``seed``: the geometric planner only; ``optimal``: seed plus the optimal-control solve."""

    SEED = "seed"
    OPTIMAL = "optimal"
