"""`rehap web` (serve the webapp) and `rehap users` (accounts).

Both are ``rehap.commands`` entry points. `rehap web` takes the gateway's
Zenoh flags (client mode by default; scouting always off) and binds
127.0.0.1 unless told otherwise; it prints ``rehap web: http://HOST:PORT/``
on stdout once it listens (``--port 0`` picks a free port).
"""

from __future__ import annotations

import argparse
import getpass
import socket
import sys
from typing import Any

from pydantic import ValidationError
from sqlalchemy import select

from rehap_gateway.api.zenoh_config import ZenohConfigError, add_zenoh_arguments, build_config, settings_from_args
from rehap_gateway.heap import freeze_startup_heap

from .settings import WebSettings, load_settings

__all__ = ["register_users", "register_web"]


def _settings_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", metavar="FILE", help="a TOML settings file (also $REHAP_WEB_CONFIG)")
    parser.add_argument("--db", metavar="URL", help="SQLAlchemy database URL (default: SQLite in the data directory)")
    parser.add_argument("--data-dir", metavar="DIR", help="where the SQLite database lives (default $XDG_STATE_HOME/rehap)")


def _load(args: argparse.Namespace, **extra: Any) -> WebSettings:
    return load_settings(args.config, db_url=args.db, data_dir=args.data_dir, **extra)


def register_web(commands: Any) -> None:
    web = commands.add_parser("web", help="serve the REST API and the console",
                              description="Serve the Rehap webapp (REST API, WebSocket live push) on HTTP.")
    web.add_argument("--host", default=None, help="address to bind (default 127.0.0.1: loopback only)")
    web.add_argument("--port", type=int, default=None, help="port (default 8080; 0 = any free port)")
    web.add_argument("--no-zenoh", action="store_true", help="run without devices (no Zenoh session)")
    _settings_arguments(web)
    add_zenoh_arguments(web, default_mode="client")
    web.set_defaults(run=run_web)


def run_web(args: argparse.Namespace) -> int:
    import uvicorn

    from .app import create_app

    try:
        settings = _load(args, host=args.host, port=args.port, zenoh_enabled=False if args.no_zenoh else None)
        zenoh = settings_from_args(args)
        if not zenoh.connect and not zenoh.listen and not zenoh.config_file:
            zenoh.connect = list(settings.zenoh_connect)
        build_config(zenoh)  # refuse a bad Zenoh config before anything starts
    except (ValueError, ValidationError, ZenohConfigError) as error:
        print(f"rehap web: {error}", file=sys.stderr)
        return 2
    try:
        listener = socket.create_server((settings.host, settings.port))
        # small responses go out at once (accepted sockets inherit it): no Nagle / delayed-ACK stall
        listener.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    except OSError as error:
        print(f"rehap web: cannot listen on {settings.host}:{settings.port}: {error.strerror}", file=sys.stderr)
        return 2
    app = create_app(settings, zenoh if settings.zenoh_enabled else None)
    port = listener.getsockname()[1]
    print(f"rehap web: http://{settings.host}:{port}/", flush=True)
    # no permessage-deflate: compressing every /api/live message (~0.5 kB of state, 10-20 a second
    # per socket) was a quarter of the event loop's time sending them; the bytes saved do not matter
    config = uvicorn.Config(app, log_level="warning", access_log=False, ws="websockets-sansio",
                            ws_per_message_deflate=False, lifespan="on")
    config.load()  # uvicorn's protocol modules imported now, so that they are frozen with the rest
    freeze_startup_heap()
    uvicorn.Server(config).run(sockets=[listener])
    return 0


def register_users(commands: Any) -> None:
    users = commands.add_parser("users", help="manage the webapp's accounts",
                                description="Add and list the webapp's users (roles admin, therapist, observer).")
    actions = users.add_subparsers(dest="action", metavar="ACTION", required=True)
    add = actions.add_parser("add", help="add a user")
    add.add_argument("name")
    add.add_argument("--role", required=True, choices=("admin", "therapist", "observer"))
    add.add_argument("--password-stdin", action="store_true", help="read the password from the first line of stdin")
    _settings_arguments(add)
    add.set_defaults(run=run_users_add)
    listing = actions.add_parser("list", help="list the users")
    _settings_arguments(listing)
    listing.set_defaults(run=run_users_list)


def _database(args: argparse.Namespace):
    from .db.engine import Database

    db = Database(_load(args).database_url)
    db.migrate()
    return db


def run_users_add(args: argparse.Namespace) -> int:
    from .auth import create_user

    if args.password_stdin:
        password = sys.stdin.readline().rstrip("\r\n")
    else:
        password = getpass.getpass(f"password for {args.name}: ")
        if getpass.getpass("again: ") != password:
            print("rehap users: the passwords differ", file=sys.stderr)
            return 2
    try:
        db = _database(args)
    except (ValueError, ValidationError) as error:
        print(f"rehap users: {error}", file=sys.stderr)
        return 2
    try:
        with db.sessions() as session:
            create_user(session, args.name, args.role, password)
            session.commit()
    except ValueError as error:
        print(f"rehap users: {error}", file=sys.stderr)
        return 2
    finally:
        db.close()
    print(f"rehap users: added {args.name} ({args.role})")
    return 0


def run_users_list(args: argparse.Namespace) -> int:
    from .db.models import User

    db = _database(args)
    with db.sessions() as session:
        for user in session.scalars(select(User).order_by(User.username)):
            state = "\tdisabled" if user.disabled else ""
            print(f"{user.username}\t{user.role}{state}")
    db.close()
    return 0
