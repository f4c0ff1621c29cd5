"""``gcs-planner replay``: placeholder until its issue lands."""

from __future__ import annotations

import argparse
import sys


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("replay", help="(not implemented yet)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    print("gcs-planner replay: not implemented yet", file=sys.stderr)
    return 2
