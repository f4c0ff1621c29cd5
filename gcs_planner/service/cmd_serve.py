"""``gcs-planner serve``: placeholder until its issue lands."""

from __future__ import annotations

import argparse
import sys


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("serve", help="(not implemented yet)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    print("gcs-planner serve: not implemented yet", file=sys.stderr)
    return 2
