"""``gcs-planner serve``: the ground-station daemon (plan requests, vehicle sessions, uploads).

Loads the map once per planning worker, keeps the MAVLink links up and serves the JSON API on
127.0.0.1:8765 by default (see ``gcs_planner/service/daemon/``).  The API token is created in
the data dir on first start and printed once.  ``--listen 127.0.0.1:0`` picks a free port; the
address actually used is written to ``DATA_DIR/daemon.json`` once the API is up.  SIGTERM or
Ctrl-C stops gracefully (running plans and uploads finish, queued plans resume next start).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import os
import signal
import socket
from pathlib import Path

from gcs_planner.errors import ConfigError
from gcs_planner.service.daemon.settings import (
    DEFAULT_LISTEN,
    DaemonSettings,
    is_loopback,
    parse_listen,
    parse_signing_key,
)

log = logging.getLogger(__name__)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "serve",
        help="run the ground-station daemon (JSON API, vehicle links, automated upload)",
        description=__doc__.split("\n\n")[0],
    )
    p.add_argument("--map", required=True, type=Path, help="city map (GeoJSON), loaded once")
    p.add_argument("--connect", action="append", default=[], metavar="CONN",
                   help="MAVLink connection string (repeatable), e.g. udpin:127.0.0.1:14550")
    p.add_argument("--listen", default=DEFAULT_LISTEN, metavar="HOST:PORT",
                   help=f"API address (default {DEFAULT_LISTEN}; port 0 = any free port)")
    p.add_argument("--data-dir", type=Path, default=Path("gcs-planner-data"),
                   help="database, token, plan folders and tlogs (default ./gcs-planner-data)")
    p.add_argument("--preset", choices=["chicago-paper"], default=None,
                   help="area, origin and cap of the daemon's plan context (requests may override)")
    p.add_argument("--auto-upload", type=int, default=None, metavar="SYSTEM_ID",
                   help="upload every plan that finishes verified to this vehicle")
    p.add_argument("--inbox", type=Path, default=None, metavar="DIR",
                   help="watched folder of plan-request JSON files")
    p.add_argument("--signing-key", default=None, metavar="HEX",
                   help="MAVLink 2 signing key for the vehicle links (64 hex digits)")
    p.add_argument("--vehicle-id", action="append", type=int, default=[], metavar="SYSTEM_ID",
                   dest="vehicle_sysids",
                   help="only this vehicle system id joins a session (repeatable; default: any "
                   "vehicle heard)")
    p.add_argument("--workers", type=int, default=max(1, min(2, os.cpu_count() or 1)),
                   help="planning processes (default: up to 2)")
    p.add_argument("--link-timeout", type=float, default=5.0, metavar="S",
                   help="silence after which a link is reopened (s, default 5)")
    p.add_argument("--basemap", default=None, metavar="URL|FILE.mbtiles|FILE.pmtiles",
                   help="basemap of the operator page: a tile URL with {z}/{x}/{y} or a local "
                        "raster MBTiles/PMTiles file (default: none, fully usable offline)")
    p.add_argument("--plan-runner", default=None, metavar="MODULE", help=argparse.SUPPRESS)
    # (developer hook: a module with load_context(map_path, preset) and
    #  run_request(context, request, out_dir, progress), replacing the plan pipeline)
    p.set_defaults(func=run)


#: connections that wait in the kernel while the daemon starts (uvicorn accepts them after)
LISTEN_BACKLOG = 2048


def listening_socket(host: str, port: int) -> socket.socket:
    """The API's TCP socket, bound and already *listening*.

    ``daemon.json`` announces the address from the app's lifespan start, which uvicorn runs
    before it starts serving the socket; a socket that was only bound refused every connection
    in that window (ECONNREFUSED: the intermittent "daemon unreachable" of the API flight
    test on a loaded machine).  Listening from the start, early connections wait in the backlog
    and are served once uvicorn accepts."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((host, port))
        sock.listen(LISTEN_BACKLOG)
    except OSError as exc:
        sock.close()
        raise ConfigError(f"--listen: cannot bind {host}:{port}: {exc}") from exc
    return sock


def _graceful_server_class():
    import uvicorn

    class GracefulServer(uvicorn.Server):
        """uvicorn's server, but a SIGTERM that ended in a clean shutdown exits 0 (uvicorn
        re-raises the signal after shutting down, which would kill the process with -15)."""

        @contextlib.contextmanager
        def capture_signals(self):
            with super().capture_signals():
                yield
                self._captured_signals[:] = [
                    s for s in self._captured_signals if s != signal.SIGTERM]

    return GracefulServer


def run(args: argparse.Namespace) -> int:
    from gcs_planner.service.daemon.app import create_app
    from gcs_planner.service.daemon.auth import TOKEN_FILE_NAME, load_or_create_token
    from gcs_planner.service.daemon.core import Daemon
    from gcs_planner.service.daemon.datadir import PRIVATE_UMASK, private_dir, write_private_text
    from gcs_planner.service.daemon.jsonlog import configure_json_logging

    if not args.map.is_file():
        raise ConfigError(f"--map: no such file {args.map}")
    basemap = None
    if args.basemap:
        from gcs_planner.service.daemon.web.basemap import parse_basemap

        basemap = parse_basemap(args.basemap)
    host, port = parse_listen(args.listen)
    from gcs_planner.link.connection import parse_connection

    for conn in args.connect:
        parse_connection(conn)  # ConfigError (exit 2) naming the bad string, before any socket
    settings = DaemonSettings(
        map_path=args.map.resolve(),
        connections=tuple(args.connect),
        data_dir=args.data_dir.resolve(),
        host=host,
        port=port,
        auto_upload_system_id=args.auto_upload,
        inbox_dir=None if args.inbox is None else args.inbox.resolve(),
        signing_key=parse_signing_key(args.signing_key),
        vehicle_system_ids=tuple(args.vehicle_sysids),
        workers=args.workers,
        preset=args.preset,
        link_timeout_s=args.link_timeout,
    )
    configure_json_logging(logging.DEBUG if args.verbose >= 2 else logging.INFO)
    os.umask(PRIVATE_UMASK)  # plan folders and anything else the daemon writes: owner only
    private_dir(settings.data_dir)
    token, created = load_or_create_token(settings.data_dir)
    if created:
        print(f"API token (saved in {settings.data_dir / TOKEN_FILE_NAME}, mode 0600): {token}",
              flush=True)
    if not is_loopback(host):
        log.warning("API listens on %s, not loopback: anyone who can reach it and has the token "
                    "can command the vehicles", host)

    sock = listening_socket(host, port)
    bound_port = sock.getsockname()[1]

    runner_kw = {}
    if args.plan_runner:
        import importlib

        try:
            module = importlib.import_module(args.plan_runner)
            runner_kw = {"init_fn": module.load_context, "run_fn": module.run_request}
        except (ImportError, AttributeError) as exc:
            raise ConfigError(f"--plan-runner: {exc}") from exc
    daemon = Daemon(settings, **runner_kw)
    info_path = settings.data_dir / "daemon.json"

    def _announce() -> None:  # after the lifespan started the daemon
        info = {"pid": os.getpid(), "host": host, "port": bound_port,
                "url": f"http://{host}:{bound_port}"}
        write_private_text(info_path, json.dumps(info))
        logging.getLogger("gcs_planner.service.daemon.events").info(
            "daemon.listening", extra={"fields": {"event": "daemon.listening", "data": info}})
        print(f"Operator page (one-time link): {web.codes.url(host, bound_port)}", flush=True)
        web.start_warm_up()

    from gcs_planner.service.daemon.web import install_web

    app = create_app(daemon, token, on_started=_announce)
    web = install_web(app, daemon, token, basemap=basemap)

    import uvicorn

    _Server = _graceful_server_class()
    config = uvicorn.Config(app, log_config=None, access_log=False, lifespan="on",
                            timeout_graceful_shutdown=20)
    server = _Server(config)
    web.server = server  # the page's event streams end when the server shuts down
    try:
        server.run(sockets=[sock])
    finally:
        info_path.unlink(missing_ok=True)
        sock.close()
    return 0 if server.started else 1
