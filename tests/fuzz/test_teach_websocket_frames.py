"""The teach proxy (/teach/v/<view>, the real viser behind the real app) under
bad frames. Random bytes, text frames, msgpack that is not a viser message
and a frame over the proxy's MAX_CLIENT_FRAME are dropped by the proxy (by
design: teach/proxy.py) and the same socket still works (a camera message
gets the scene drawn). Viser message types with random fields that viser could not build are
dropped by the proxy (viser would drop that client); the socket goes on."""

from __future__ import annotations

import inspect
from concurrent.futures import CancelledError
from contextlib import suppress
from pathlib import Path

import msgspec
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from rehap_webapp.teach.proxy import MAX_CLIENT_FRAME

from fuzz_test_fixtures import PATIENT, fixtures
from support.modules import load_module

teach_helpers = load_module("teach_test_fixtures", Path(__file__).parents[1] / "teach" / "conftest.py")
ORIGIN = {"origin": "https://testserver"}


def _viser_message_types() -> list[str]:
    import viser._messages as messages

    return sorted(name for name, cls in inspect.getmembers(messages, inspect.isclass)
                  if issubclass(cls, messages.Message) and cls is not messages.Message and not name.startswith("_"))


field_values = st.recursive(
    st.none() | st.booleans() | st.integers(-2**63, 2**64 - 1) | st.floats() | st.text(max_size=12) | st.binary(max_size=12),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=6), inner, max_size=3),
    max_leaves=8,
)
viser_like = st.builds(lambda kind, fields: {"type": kind, **fields}, st.sampled_from(_viser_message_types()),
                       st.dictionaries(st.sampled_from(["uuid", "updates", "value", "name", "wxyz", "position", "x"]),
                                       field_values, max_size=4))
not_viser_messages = st.one_of(
    st.binary(max_size=200),
    st.text(max_size=50),  # a text frame: viser speaks binary only
    field_values.map(msgspec.msgpack.encode),
    st.dictionaries(st.sampled_from(["type", "uuid"]), field_values, max_size=2)
    .filter(lambda m: not isinstance(m.get("type"), str)).map(msgspec.msgpack.encode),
)


def _open_view(therapist) -> str:
    patient = therapist.post("/api/patients", json=PATIENT).json()["id"]
    reply = therapist.post("/api/teach/session", json={"patient_id": patient, "routine_text": "t10a10b5\n"})
    assert reply.status_code == 200, reply.text
    return reply.json()["view"]


def _connect(therapist, view: str):
    return therapist.websocket_connect(f"wss://testserver/teach/v/{view}",
                                       subprotocols=[teach_helpers.viser_subprotocol()], headers=ORIGIN)


def _close(session) -> None:
    # TestClient cancels the app as the socket closes; the proxy's close handshake with viser may
    # still be running then, which TestClient reports as CancelledError (tests/teach does the same)
    with suppress(CancelledError):
        session.__exit__(None, None, None)


@pytest.fixture
def teach_web(tmp_path):
    web = fixtures.make_web(tmp_path / "web", zenoh=None)
    yield web
    web.close()


def test_frames_that_are_not_viser_messages_are_dropped_and_the_socket_goes_on(teach_web) -> None:
    therapist = teach_web.client("therapist")
    teach = teach_web.app.state.teach
    view = _open_view(therapist)
    session = _connect(therapist, view)
    ws = session.__enter__()
    try:
        @settings(max_examples=150, deadline=None, database=None, suppress_health_check=list(HealthCheck))
        @given(not_viser_messages)
        def send(frame) -> None:
            (ws.send_text if isinstance(frame, str) else ws.send_bytes)(frame)

        send()
        ws.send_bytes(b"\x81" + b"\x00" * MAX_CLIENT_FRAME)  # oversized: dropped by the proxy, unread
        ws.send_bytes(teach_helpers.camera_message())
        assert fixtures.wait_for(lambda: len(teach.scenes(view)) == 1, 20), "the socket no longer reaches viser"
        assert teach_helpers.server_messages(ws.receive_bytes())  # viser's own windows
    finally:
        _close(session)


@pytest.mark.filterwarnings("ignore:\\[viser\\]:UserWarning")  # viser warns of each field of the wrong type
def test_malformed_viser_messages_leave_viser_serving_everyone_else(teach_web) -> None:
    """Viser drops the connection of a client that sends a message it cannot build (a missing
    field: viser/infra/_messages.py raises in its handler); the proxy then closes the browser's
    socket. Viser itself, and every other client, go on."""
    therapist = teach_web.client("therapist")
    view = _open_view(therapist)
    sent = 0

    @settings(max_examples=40, deadline=None, database=None, suppress_health_check=list(HealthCheck))
    @given(viser_like)
    def send(message) -> None:
        nonlocal sent
        session = _connect(therapist, view)
        ws = session.__enter__()
        try:
            ws.send_bytes(msgspec.msgpack.encode(message))
            sent += 1
        finally:
            _close(session)

    send()
    assert sent >= 20
    _assert_a_new_client_gets_the_scene(teach_web, therapist, view)


def test_a_malformed_viser_message_is_dropped_and_the_socket_goes_on(teach_web) -> None:
    therapist = teach_web.client("therapist")
    teach = teach_web.app.state.teach
    view = _open_view(therapist)
    session = _connect(therapist, view)
    ws = session.__enter__()
    try:
        ws.send_bytes(msgspec.msgpack.encode({"type": "GuiUpdateMessage", "uuid": 7}))  # no "updates"
        ws.send_bytes(teach_helpers.camera_message())
        assert fixtures.wait_for(lambda: len(teach.scenes(view)) == 1, 10)
        assert teach_helpers.server_messages(ws.receive_bytes())
    finally:
        _close(session)


def _assert_a_new_client_gets_the_scene(web, therapist, view: str) -> None:
    session = _connect(therapist, view)
    ws = session.__enter__()
    try:
        ws.send_bytes(teach_helpers.camera_message())
        assert fixtures.wait_for(lambda: len(web.app.state.teach.scenes(view)) == 1, 20)
        assert teach_helpers.server_messages(ws.receive_bytes())
    finally:
        _close(session)
    assert web.app.state.teach.refused_by_server == 0
