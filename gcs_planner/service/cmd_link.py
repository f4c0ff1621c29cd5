"""``gcs-planner link``: placeholder until its issue lands."""

from __future__ import annotations

import argparse
import sys


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("link", help="(not implemented yet)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    print("gcs-planner link: not implemented yet", file=sys.stderr)
    return 2
