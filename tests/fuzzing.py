"""Shared pieces of the fuzz suite (issue 18): case counts, seeded mutators, the tally.

``GCS_FUZZ_SCALE`` multiplies every surface's case count: CI (``make test``) runs the base
count (at least 2,000 per surface), ``make fuzz`` sets it to 50 (100,000+ per surface).  With
``GCS_FUZZ_REPORT=FILE`` each surface appends one JSON line
``{"surface", "cases", "crashes", "hangs", "wrong", "clean_errors", "accepted"}`` to FILE (the
table of the issue's closing note); a test fails on any crash, hang or wrong result anyway.
"""

from __future__ import annotations

import json
import os
import random
import time
from dataclasses import asdict, dataclass, field
from typing import Any

BASE_CASES = 2000


def scale() -> int:
    try:
        return max(1, int(os.environ.get("GCS_FUZZ_SCALE", "1")))
    except ValueError:
        return 1


def cases(base: int = BASE_CASES) -> int:
    """How many cases a surface runs (``base`` x ``GCS_FUZZ_SCALE``)."""
    return base * scale()


@dataclass
class Tally:
    """Outcome counts of one surface."""

    surface: str
    cases: int = 0
    crashes: int = 0
    hangs: int = 0
    wrong: int = 0
    clean_errors: int = 0
    accepted: int = 0
    examples: set = field(default_factory=set, compare=False)

    def report(self) -> None:
        path = os.environ.get("GCS_FUZZ_REPORT")
        if path:
            with open(path, "a", encoding="utf-8") as fh:
                row = {k: v for k, v in asdict(self).items() if k != "examples"}
                fh.write(json.dumps({**row, "scale": scale(),
                                     "t_unix": round(time.time())}) + "\n")

    def check(self) -> None:
        assert self.cases > 0
        assert (self.crashes, self.hangs, self.wrong) == (0, 0, 0), (
            {k: v for k, v in asdict(self).items() if k != "examples"},
            sorted(self.examples)[:10])


# ------------------------------------------------------------------ seeded mutators
NASTY_NUMBERS: tuple[Any, ...] = (
    0, -1, 1, 2**31, -(2**31) - 1, 2**53 + 1, 2**64, 10**12, int("9" * 400), -int("4" * 400),
    0.5, -0.0, 1e-308, 1e308, -1e308, 1e39, 3.5e38, 1e30, -1e30, 1e6, -500.0, 90.0000001,
    -180.5, 181.0, float("nan"), float("inf"), float("-inf"),
)
NASTY_STRINGS: tuple[str, ...] = (
    "", " ", "null", "NaN", "Infinity", "-Infinity", "1e999", "9" * 400, "x" * 5000, "\x00",
    "é", "\ud800", "600ft", "1e308m", "1e9m", "-4m", "0m", "12 parsecs", "68 ft", "5m,5m",
    "41.88,-87.63", "inf m", "nanm", "1e-400m", "--1m", "1..2m", ",", "ft",
)


def nasty_leaf(rng: random.Random) -> Any:
    k = rng.randrange(6)
    if k == 0:
        return rng.choice(NASTY_NUMBERS)
    if k == 1:
        return rng.choice(NASTY_STRINGS)
    if k == 2:
        return rng.choice((None, True, False, [], {}))
    if k == 3:
        return rng.uniform(-1e4, 1e4)
    if k == 4:
        return rng.randint(-70000, 70000)
    return [rng.choice(NASTY_NUMBERS) for _ in range(rng.randrange(4))]


def mutate_json(rng: random.Random, doc: Any, n: int | None = None) -> Any:
    """A copy of ``doc`` with ``n`` (1-4) random leaves, keys or containers replaced."""
    doc = json.loads(json.dumps(doc))
    for _ in range(n if n is not None else rng.randint(1, 4)):
        doc = _mutate_once(rng, doc)
    return doc


def _mutate_once(rng: random.Random, node: Any) -> Any:
    path = []
    cur = node
    while isinstance(cur, (dict, list)) and cur and rng.random() < 0.8:
        if isinstance(cur, dict):
            key = rng.choice(list(cur))
        else:
            key = rng.randrange(len(cur))
        path.append((cur, key))
        cur = cur[key]
    if not path:
        return nasty_leaf(rng)
    parent, key = path[-1]
    op = rng.randrange(5)
    if op <= 1:
        parent[key] = nasty_leaf(rng)
    elif op == 2 and isinstance(parent, dict):
        del parent[key]
    elif op == 2:
        parent.pop(key)
    elif op == 3:
        parent[key] = [parent[key]] if rng.random() < 0.5 else {"x": parent[key]}
    elif isinstance(parent, dict):
        parent[rng.choice(["extra", "", "\x00", "type", "items"])] = nasty_leaf(rng)
    else:
        parent.insert(key, nasty_leaf(rng))
    return node


def dumps_loose(doc: Any) -> str:
    """JSON text allowing NaN/Infinity (as a careless writer would produce)."""
    return json.dumps(doc, allow_nan=True)


def mutate_text(rng: random.Random, text: str) -> str:
    """Byte-level damage to a text: truncation, deletions, insertions, swaps."""
    s = list(text)
    for _ in range(rng.randint(1, 3)):
        if not s:
            break
        i = rng.randrange(len(s))
        k = rng.randrange(5)
        if k == 0:
            del s[i:]
        elif k == 1:
            del s[i:i + rng.randint(1, 8)]
        elif k == 2:
            s[i:i] = list(rng.choice(NASTY_STRINGS)[:50])
        elif k == 3:
            s[i] = rng.choice("\t\n,.-+e0123456789 x\x00{}[]\"")
        else:
            j = rng.randrange(len(s))
            s[i], s[j] = s[j], s[i]
    return "".join(s)
