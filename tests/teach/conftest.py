"""Fixtures for teach mode: a webapp (no Zenoh) whose shutdown must stop
viser, the therapist, a patient. The helpers live in teach_harness.py (a
module of its own name: tests/teach and tests/console collect together) and
are re-exported here for tests that load this file by its path (tests/fuzz)."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any, Iterator

import pytest

from support.modules import load_module

# also when this file is loaded by path, with tests/teach not on sys.path
load_module("teach_harness", Path(__file__).with_name("teach_harness.py"))

from teach_harness import (  # noqa: E402, F401  (cheap_argon2: an autouse fixture; the rest re-exported)
    PASSWORDS, PATIENT, camera_message, cheap_argon2, client_message, free_port, make_web, server_messages,
    viser_subprotocol, wait_for,
)


@pytest.fixture
def web(tmp_path) -> Iterator[Any]:
    w = make_web(tmp_path / "web", zenoh=None)
    yield w
    w.close()
    assert not w.app.state.teach.started, "the app's shutdown must stop viser"


@pytest.fixture
def therapist(web):
    return web.client("therapist")


@pytest.fixture
def patient_id(therapist) -> int:
    reply = therapist.post("/api/patients", json=PATIENT)
    assert reply.status_code == 201, reply.text
    return reply.json()["id"]
