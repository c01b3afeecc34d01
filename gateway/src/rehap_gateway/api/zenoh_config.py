"""Zenoh session configs: loopback by default, multicast scouting and gossip off.

Zenoh's own defaults scout by multicast on 224.0.0.224 and listen on every
interface (DESIGN §10). Nothing here ever produces such a config:

- :func:`build_config` makes one from a mode, endpoints, credentials and
  TLS files, with scouting off and loopback endpoints unless told others;
- :func:`load_config_file` reads a user's JSON5 file and *refuses* it
  (:class:`ZenohConfigError`, with a message saying what to write) if it
  enables multicast scouting or gossip, leaves them at zenoh's default (on),
  or names no endpoints, so a clinic's file cannot silently scout its LAN.

The gateway is a router listening on ``tcp/127.0.0.1:7447`` by default;
clients (webapp, monitor) connect to it in client mode.
"""

from __future__ import annotations

import json
import os
import re
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

import zenoh

__all__ = [
    "DEFAULT_ENDPOINT",
    "PASSWORD_ENV",
    "ZenohConfigError",
    "ZenohSettings",
    "add_zenoh_arguments",
    "build_config",
    "load_config_file",
    "settings_from_args",
]

Mode = Literal["router", "peer", "client"]
DEFAULT_PORT = 7447
DEFAULT_ENDPOINT = f"tcp/127.0.0.1:{DEFAULT_PORT}"
PASSWORD_ENV = "REHAP_ZENOH_PASSWORD"  # never a flag: flags show in `ps`
_ENDPOINT = re.compile(r"^(tcp|tls|udp|quic|ws|unixsock-stream|unixpipe)/\S+$")
_SCOUTING_OFF = {"multicast": {"enabled": False}, "gossip": {"enabled": False}}


class ZenohConfigError(ValueError):
    """A Zenoh configuration this project refuses to use; the message says why."""


@dataclass
class ZenohSettings:
    """What a session needs; the defaults are those of a gateway on loopback."""

    mode: Mode | None = "router"  # None: the config file's own (peer if it has none)
    listen: list[str] = field(default_factory=list)
    connect: list[str] = field(default_factory=list)
    user: str | None = None
    password: str | None = None
    tls_root_ca: str | None = None  # CA that signed the peer's certificate
    tls_certificate: str | None = None  # ours (listen side, and connect side with mTLS)
    tls_private_key: str | None = None
    tls_mtls: bool = False
    config_file: str | None = None  # a JSON5 file to start from (validated)

    @classmethod
    def for_client(cls, connect: list[str] | None = None, **kw: Any) -> "ZenohSettings":
        """A client session that connects to ``connect`` (default: the local gateway)."""
        return cls(mode="client", connect=list(connect or [DEFAULT_ENDPOINT]), **kw)

    @classmethod
    def for_gateway(cls, listen: list[str] | None = None, connect: list[str] | None = None, **kw: Any) -> "ZenohSettings":
        return cls(mode="router", listen=list(listen or [DEFAULT_ENDPOINT]), connect=list(connect or []), **kw)


def _check_endpoint(endpoint: str) -> str:
    if not _ENDPOINT.match(endpoint):
        raise ZenohConfigError(
            f"Zenoh endpoint {endpoint!r} is not valid: write PROTOCOL/ADDRESS:PORT, e.g. {DEFAULT_ENDPOINT}"
        )
    return endpoint


def _endpoints_for(value: Any, mode: str) -> list[str]:
    """Zenoh allows a list or a per-mode dict ({"router": [...], "peer": [...]})."""
    if value is None:
        return []
    if isinstance(value, dict):
        return list(value.get(mode) or [])
    return list(value)


_ZENOH_DEFAULT_LISTEN = json.loads(zenoh.Config().get_json("listen/endpoints"))


def load_config_file(path: str | os.PathLike[str]) -> zenoh.Config:
    """Read and validate a user's JSON5 config; ZenohConfigError if it is unsafe or unreadable."""
    path = Path(path)
    try:
        text = path.read_text("utf-8")
    except OSError as error:
        raise ZenohConfigError(f"cannot read Zenoh config {path}: {error.strerror}") from error
    try:
        config = zenoh.Config.from_json5(text)
    except Exception as error:  # zenoh raises ZError / ValueError with its own text
        raise ZenohConfigError(f"Zenoh config {path} is not valid: {error}") from error
    _check_scouting_off(config, str(path))
    return config


def _get(config: zenoh.Config, key: str) -> Any:
    return json.loads(config.get_json(key))


def _check_scouting_off(config: zenoh.Config, origin: str) -> None:
    for what in ("multicast", "gossip"):
        if _get(config, f"scouting/{what}/enabled") is not False:
            raise ZenohConfigError(
                f"Zenoh config {origin} leaves {what} scouting on (zenoh's default): this project never "
                f"scouts. Add  scouting: {{multicast: {{enabled: false}}, gossip: {{enabled: false}}}}"
            )


def _check_endpoints(config: zenoh.Config, origin: str) -> None:
    mode = _get(config, "mode") or "peer"
    listen_raw = _get(config, "listen/endpoints")
    connect = _endpoints_for(_get(config, "connect/endpoints"), mode)
    listen = _endpoints_for(listen_raw, mode)
    if mode in ("router", "peer") and listen_raw == _ZENOH_DEFAULT_LISTEN:
        raise ZenohConfigError(
            f"Zenoh config {origin} names no listen endpoints, so zenoh would listen on every interface "
            f"({', '.join(listen)}). Name them, e.g. listen: {{endpoints: [\"{DEFAULT_ENDPOINT}\"]}} "
            "(or pass --listen), or use an empty list to listen nowhere"
        )
    if not listen and not connect:
        raise ZenohConfigError(
            f"Zenoh config {origin} names no endpoints at all: with scouting off it could reach nobody. "
            f"Add listen or connect endpoints, e.g. connect: {{endpoints: [\"{DEFAULT_ENDPOINT}\"]}}"
        )
    for endpoint in [*listen, *connect]:
        _check_endpoint(endpoint)


def build_config(settings: ZenohSettings | None = None) -> zenoh.Config:
    """A ``zenoh.Config`` from ``settings`` (default: a loopback gateway router).

    Endpoints given in ``settings`` replace the file's; scouting is forced
    off whatever the file says only after the file was checked (a file that
    turns it on is refused, not silently fixed: its author meant something).
    """
    settings = settings or ZenohSettings.for_gateway()
    origin = settings.config_file or "built from flags"
    if settings.config_file:
        config = load_config_file(settings.config_file)
        if settings.mode is not None:  # flags override the file only where given
            config.insert_json5("mode", json.dumps(settings.mode))
    else:
        mode = settings.mode or "router"
        settings = replace(settings, mode=mode)
        config = zenoh.Config.from_json5(json.dumps({"mode": mode, "scouting": _SCOUTING_OFF}))
        if settings.mode in ("router", "peer") and not settings.listen and not settings.connect:
            settings = replace(settings, listen=[DEFAULT_ENDPOINT])
        if settings.mode == "client" and not settings.connect:
            settings = replace(settings, connect=[DEFAULT_ENDPOINT])
        # never zenoh's "every interface" default, even for a router that only connects out
        config.insert_json5("listen/endpoints", json.dumps([]))
    if settings.listen:
        config.insert_json5("listen/endpoints", json.dumps([_check_endpoint(e) for e in settings.listen]))
    if settings.connect:
        config.insert_json5("connect/endpoints", json.dumps([_check_endpoint(e) for e in settings.connect]))
    if settings.user is not None:
        if not settings.password:
            raise ZenohConfigError(f"Zenoh user {settings.user!r} given without a password (set ${PASSWORD_ENV})")
        config.insert_json5("transport/auth/usrpwd/user", json.dumps(settings.user))
        config.insert_json5("transport/auth/usrpwd/password", json.dumps(settings.password))
    tls = {
        "root_ca_certificate": settings.tls_root_ca,
        "listen_certificate": settings.tls_certificate,
        "listen_private_key": settings.tls_private_key,
    }
    if settings.tls_mtls:
        tls.update(
            enable_mtls=True,
            connect_certificate=settings.tls_certificate,
            connect_private_key=settings.tls_private_key,
        )
    for key, value in tls.items():
        if value is None:
            continue
        if isinstance(value, str) and not Path(value).is_file():
            raise ZenohConfigError(f"TLS file {value} ({key}) does not exist")
        config.insert_json5(f"transport/link/tls/{key}", json.dumps(value))
    _check_scouting_off(config, origin)
    _check_endpoints(config, origin)
    return config


# --------------------------------------------------------------------------
# the same flags on every command that opens a session


def add_zenoh_arguments(parser: Any, *, default_mode: Mode) -> None:
    group = parser.add_argument_group("Zenoh (multicast scouting and gossip are always off)")
    group.add_argument(
        "--listen", action="append", default=[], metavar="ENDPOINT",
        help=f"listen on ENDPOINT (repeatable; gateway default {DEFAULT_ENDPOINT})",
    )
    group.add_argument(
        "--connect", action="append", default=[], metavar="ENDPOINT",
        help=f"connect to ENDPOINT (repeatable; client default {DEFAULT_ENDPOINT})",
    )
    group.add_argument("--zenoh-config", metavar="FILE", help="a JSON5 Zenoh config to start from (validated)")
    group.add_argument(
        "--zenoh-mode", choices=("router", "peer", "client"), default=None,
        help=f"session mode (default {default_mode})",
    )
    group.add_argument("--zenoh-user", metavar="USER", help=f"user/password auth; the password is read from ${PASSWORD_ENV}")
    group.add_argument("--zenoh-tls-ca", metavar="PEM", help="TLS root CA certificate (use tls/ endpoints)")
    group.add_argument("--zenoh-tls-cert", metavar="PEM", help="our TLS certificate")
    group.add_argument("--zenoh-tls-key", metavar="PEM", help="our TLS private key")
    group.add_argument("--zenoh-mtls", action="store_true", help="mutual TLS (also present our certificate when connecting)")
    parser.set_defaults(_zenoh_default_mode=default_mode)


def settings_from_args(args: Any) -> ZenohSettings:
    # with a file, its mode stands unless --zenoh-mode is given
    default_mode = None if args.zenoh_config else args._zenoh_default_mode
    return ZenohSettings(
        mode=args.zenoh_mode or default_mode,
        listen=list(args.listen),
        connect=list(args.connect),
        user=args.zenoh_user,
        password=os.environ.get(PASSWORD_ENV) if args.zenoh_user else None,
        tls_root_ca=args.zenoh_tls_ca,
        tls_certificate=args.zenoh_tls_cert,
        tls_private_key=args.zenoh_tls_key,
        tls_mtls=args.zenoh_mtls,
        config_file=args.zenoh_config,
    )
