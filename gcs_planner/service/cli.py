"""``gcs-planner`` command line: dispatch to sub-command modules and map errors to exit codes.

Each sub-command lives in its own ``cmd_*`` module exposing ``register(subparsers)``; the parser
it adds sets ``func`` to a callable taking the parsed namespace and returning an exit code.
Errors derived from :class:`~gcs_planner.errors.PlannerError` are printed as one or a few lines
on stderr and mapped to their ``exit_code``; a traceback is shown only with ``--debug``.

Exit codes (README, Command line): 0 success; 2 usage or configuration error; 3 bad map or plan input;
4 no path; 5 trajectory infeasible or not verified; 6 link or upload failure.

Start-up is lazy: only the module of the command being run is imported (``gcs-planner --help``
and ``version`` import no numpy, pyproj, CasADi, matplotlib, FastAPI or pymavlink; ``map info``
only what reading a map needs).  The other commands appear in ``--help`` from :data:`COMMANDS`,
whose help lines a test keeps equal to the modules' own.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import re
import sys
from collections.abc import Sequence
from typing import NoReturn

from gcs_planner.errors import PlannerError

EXIT_OK = 0
EXIT_USAGE = 2

#: Sub-commands in the order ``--help`` lists them: name -> (module, one-line help).  The module's
#: ``register(sub)`` adds the real parser; the help line here must match it (tested).
COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("gcs_planner.service.cmd_demo",
             "the main job: the paper's scenarios on the embedded Chicago map"),
    "map": ("gcs_planner.service.cmd_map", "inspect a city map (info) or draw it (show)"),
    "plan": ("gcs_planner.service.cmd_plan", "plan a path (seed or optimal) and write plan files"),
    "upload": ("gcs_planner.service.cmd_link", "upload a plan's mission (and fence) to a vehicle"),
    "fly": ("gcs_planner.service.cmd_link",
            "upload or stream a plan, arm, start, follow to the end"),
    "serve": ("gcs_planner.service.cmd_serve",
              "run the ground-station daemon (JSON API, vehicle links, automated upload)"),
    "replay": ("gcs_planner.service.cmd_replay",
               "read a recorded MAVLink/onboard log; planned vs flown"),
    "version": ("gcs_planner.service.cmd_version",
                "versions of gcs-planner and its key dependencies"),
}

#: Sub-command modules (each once), in ``--help`` order.
COMMAND_MODULES = tuple(dict.fromkeys(module for module, _ in COMMANDS.values()))


class _Parser(argparse.ArgumentParser):
    """argparse that exits with code 2 and a one-line message (its default, made explicit)."""

    def error(self, message: str) -> None:  # pragma: no cover - argparse contract
        self.print_usage(sys.stderr)
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


def _chosen_command(argv: Sequence[str]) -> str | None:
    """The sub-command named in ``argv`` (the first word that is not a global option)."""
    for word in argv:
        if word == "--":
            return None
        if not word.startswith("-"):
            return word if word in COMMANDS else None
    return None


def build_parser(command: str | None = None, *, full: bool = False) -> argparse.ArgumentParser:
    """The argument parser.  With ``command`` only that command's module is imported and its
    real parser registered; the others are listed by name and help line.  ``full`` registers
    every command's real parser."""
    parser = _Parser(
        prog="gcs-planner",
        description="Path service for small unmanned aircraft among tall buildings.",
    )
    parser.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    wanted = set(COMMAND_MODULES) if full else (
        {COMMANDS[command][0]} if command in COMMANDS else set())
    registered: set[str] = set()
    for name, (module, help_line) in COMMANDS.items():
        if module in wanted:
            if module not in registered:
                importlib.import_module(module).register(sub)
                registered.add(module)
        else:
            sub.add_parser(name, help=help_line, add_help=False)
    return parser


#: A value that starts like a negative number: "-33.86,151.21", "-5m,-10m", "-12.5".
_NEGATIVE_VALUE = re.compile(r"^-(\d|\.\d)")
#: Global flags that may also be written after the sub-command.
_GLOBAL_FLAGS = ("--debug",)


def normalize_argv(argv: Sequence[str]) -> list[str]:
    """``--start -33.86,151.21`` → ``--start=-33.86,151.21`` (argparse would take the value for
    an option), and global flags such as ``--debug`` moved before the sub-command."""
    out: list[str] = []
    moved: list[str] = []
    for token in argv:
        if token in _GLOBAL_FLAGS:
            moved.append(token)
            continue
        prev = out[-1] if out else ""
        if (_NEGATIVE_VALUE.match(token) and prev.startswith("--") and "=" not in prev
                and prev not in _GLOBAL_FLAGS and prev != "--"):
            out[-1] = f"{prev}={token}"
            continue
        out.append(token)
    return moved + out


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the process exit code."""
    argv = normalize_argv(list(sys.argv[1:] if argv is None else argv))
    parser = build_parser(_chosen_command(argv))
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.WARNING - 10 * min(args.verbose, 2),
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
        stream=sys.stderr,
    )
    func = getattr(args, "func", None)
    if func is None:
        parser.print_help(sys.stderr)
        return EXIT_USAGE
    try:
        return int(func(args) or 0)
    except PlannerError as exc:
        if args.debug:
            raise
        print(f"gcs-planner {args.command}: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print("gcs-planner: interrupted", file=sys.stderr)
        return 130


#: Commands after which :func:`run` ends the process with :func:`fast_exit`: one-shot commands
#: whose every output is a closed file or a flushed stream by the time they return.
FAST_EXIT_COMMANDS = frozenset({"plan"})


def fast_exit(code: int) -> NoReturn:
    """End the process now: the ``atexit`` handlers run (logging is flushed and closed,
    multiprocessing stops its daemonic children, ``weakref.finalize`` callbacks such as temporary
    directories' run), stdout and stderr are flushed, then ``os._exit``.  Skipped is only the
    interpreter's teardown of its modules and objects (0.1-0.3 s after the numerical stack has
    been imported), which writes nothing.  Falls back to a normal exit while another non-daemon
    thread is alive (the interpreter would wait for it)."""
    import atexit
    import os
    import threading

    main_thread = threading.main_thread()
    if any(t is not main_thread and not t.daemon and t.is_alive() for t in threading.enumerate()):
        raise SystemExit(code)
    try:
        atexit._run_exitfuncs()
    finally:
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (OSError, ValueError, AttributeError):
                pass
        os._exit(code)


def run(argv: Sequence[str] | None = None) -> NoReturn:
    """The console script and ``python -m gcs_planner``: :func:`main`, then the exit (a
    :func:`fast_exit` after the commands of :data:`FAST_EXIT_COMMANDS`)."""
    words = normalize_argv(list(sys.argv[1:] if argv is None else argv))
    code = main(words)
    if _chosen_command(words) in FAST_EXIT_COMMANDS:
        fast_exit(code)
    raise SystemExit(code)


if __name__ == "__main__":  # pragma: no cover
    run()
