"""Closed sets named by strings at the edge: the one home of "string → enum member".

Enums that the CLI, config files or the daemon's API name by string derive from
:class:`ParseableEnum`; ``Cls.parse(text)`` accepts a member, its value or its name (any case,
``-`` for ``_``) and otherwise raises :class:`~gcs_planner.errors.ConfigError` listing the
valid names, e.g. ``firmware: unknown 'apm'; valid: px4, ardupilot``.  The label before the
colon is the class's ``__label__`` (default: the class name in lower case).

The closed sets the core and the service share live here too (one definition each, light to
import): :class:`Scenario` (the optimal-control problem) and :class:`SearchMode` (the seed's
channel search); ``trajectory`` and ``planning`` re-export them.
"""

from __future__ import annotations

from enum import Enum
from typing import Any, TypeVar

from gcs_planner.errors import ConfigError

E = TypeVar("E", bound=Enum)


def enum_label(cls: type[Enum]) -> str:
    """The name used for ``cls`` in error messages."""
    return str(getattr(cls, "__label__", None) or cls.__name__.lower())


def parse_enum(cls: type[E], value: Any, what: str | None = None) -> E:
    """``value`` (a member, its value or its name) as a member of ``cls``.

    Raises
    ------
    ConfigError
        Naming ``what`` (default: the class's label), the value given and the valid values.
    """
    if isinstance(value, cls):
        return value
    text = str(value).strip()
    for member in cls:
        if str(member.value).lower() == text.lower():
            return member
    key = text.upper().replace("-", "_")
    if key in cls.__members__:
        return cls.__members__[key]
    valid = ", ".join(str(m.value) for m in cls)
    raise ConfigError(f"{what or enum_label(cls)}: unknown {value!r}; valid: {valid}")


class ParseableEnum(Enum):
    """An enum with :meth:`parse` (see the module docstring)."""

    @classmethod
    def parse(cls, value: Any, what: str | None = None):
        return parse_enum(cls, value, what)


class Scenario(ParseableEnum):
    """Which optimal-control problem is solved.

    ``HEADING``: speed fixed at the maximum, one control (heading acceleration ψ), five states.
    ``SPEED``: controls ψ and the speed rate a, six states, speed between the limits.
    """

    __label__ = "scenario"

    HEADING = "heading"
    SPEED = "speed"


class SearchMode(ParseableEnum):
    """Channel search mode of the seed.

    FIRST: the first channel A* finds (the paper's Triplanner; locally shortest).
    BEST: branch and bound over channels until no channel can be shorter by more than the
    tolerance (within 1 % of the exact shortest path with clearance on test maps).
    """

    __label__ = "search"

    FIRST = "first"
    BEST = "best"
