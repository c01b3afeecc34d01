"""Teach mode's test helpers (fixtures in conftest.py; a module of its own
name so that tests/teach and tests/console collect together): the webapp's
own fixtures (tests/webapp/conftest.py, loaded under another name), and
helpers that speak viser's wire format (msgpack client -> server;
zstd-compressed msgpack windows server -> client)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import msgspec
import zstandard

from support.modules import load_module

webapp_fixtures = load_module("webapp_test_fixtures", Path(__file__).parents[1] / "webapp" / "conftest.py")

PATIENT = webapp_fixtures.PATIENT  # femur 0..60, tibia 0..90, 10 deg/s each; 1.70 m
make_web = webapp_fixtures.make_web
free_port = webapp_fixtures.free_port
wait_for = webapp_fixtures.wait_for
PASSWORDS = webapp_fixtures.PASSWORDS
cheap_argon2 = webapp_fixtures.cheap_argon2


def viser_subprotocol() -> str:
    import viser

    return f"viser-v{viser.__version__}"


def client_message(kind: str, **fields: Any) -> bytes:
    """A client -> server viser message as the browser sends it."""
    return msgspec.msgpack.encode({"type": kind, **fields})


def server_messages(frame: bytes) -> list[dict[str, Any]]:
    """The messages of one server -> client window."""
    size = int.from_bytes(frame[0:8], "little")
    compressed = int.from_bytes(frame[8:16], "little")
    inner = zstandard.ZstdDecompressor().decompress(frame[16:16 + compressed], max_output_size=size)
    return list(msgspec.msgpack.decode(inner)["messages"])


def camera_message() -> bytes:
    """What a browser sends first (viser counts a client as connected after it)."""
    return client_message("ViewerCameraMessage", wxyz=(1.0, 0.0, 0.0, 0.0), position=(0.0, -2.0, 0.5),
                          image_height=800, image_width=1280, fov=1.0, near=0.01, far=100.0,
                          look_at=(0.0, 0.0, 0.0), up_direction=(0.0, 0.0, 1.0))
