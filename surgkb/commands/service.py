"""``surgkb serve [--host 127.0.0.1] [--port 8000] [--db PATH]``: run the HTTP API."""

from __future__ import annotations

import argparse
import signal

from surgkb.commands._args import UsageError, service_settings


def _serve(args: argparse.Namespace) -> int:
    import uvicorn

    from service.app import create_app
    from service.logs import configure_json_logging

    settings = service_settings(host=args.host, port=args.port, db=args.db)
    if settings.db_path.is_dir():
        raise UsageError(f"setting --db (or SURGKB_DB): {settings.db_path} is a directory")
    configure_json_logging("DEBUG" if args.verbose else settings.log_level)
    app = create_app(settings)
    # uvicorn shuts down gracefully on SIGTERM and then raises it again under the handler it
    # found: the default one, so a server ends by the signal (surgkb's own would exit 143).
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    uvicorn.run(
        app,
        host=settings.host,
        port=settings.port,
        log_config=None,
        access_log=False,
        timeout_graceful_shutdown=5,
    )
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "serve",
        help="run the reasoning service (HTTP API)",
        description="Serve the HTTP API; settings also come from SURGKB_* variables "
        "(SURGKB_BACKENDS, SURGKB_DECISION_TIMEOUT, SURGKB_TOKEN, SURGKB_DATA_DIR, ...).",
    )
    parser.add_argument("--host", help="interface to bind (default 127.0.0.1, loopback)")
    parser.add_argument("--port", type=int, help="TCP port (default 8000)")
    parser.add_argument("--db", help="SQLite file (default <data dir>/surgkb.sqlite3)")
    parser.set_defaults(handler=_serve)
