"""/api/live under bad frames, on the real server (uvicorn on 127.0.0.1):
random text gets a JSON answer (``settings`` or an ``error`` saying what was
not understood) and the socket stays open; a binary frame closes it with
1003, an oversized text frame with 1009, broken WebSocket framing with 1002;
the server keeps serving other clients and never answers with a traceback."""

from __future__ import annotations

import json
import socket

import pytest
from hypothesis import HealthCheck, given, settings, strategies as st
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from rehap_webapp.live import MAX_MESSAGE_CHARS

json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=20),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.sampled_from(["state_hz", "devices", "x"]) | st.text(max_size=8), inner, max_size=4),
    max_leaves=12,
)
frames = st.one_of(
    json_values.map(json.dumps),
    st.text(max_size=300),
    st.integers(1, 3000).map(lambda depth: "[" * depth + "]" * depth),  # nesting deeper than json's recursion
)


@pytest.fixture
def live(served):
    url = served.url.replace("http://", "ws://") + "/api/live"
    headers = {"Authorization": f"Bearer {served.token('observer')}"}

    def open_socket():
        ws = connect(url, additional_headers=headers, open_timeout=30, proxy=None)
        assert json.loads(ws.recv(timeout=30))["topic"] == "hello"
        return ws

    return open_socket


def _answer(ws) -> dict:
    """The next answer to a request (throttled state could come between; there is no device here)."""
    return json.loads(ws.recv(timeout=30))


def test_random_text_frames_are_answered_and_the_socket_stays_open(live) -> None:
    ws = live()
    try:
        @settings(max_examples=150, deadline=None, database=None, suppress_health_check=list(HealthCheck))
        @given(frames)
        def send(frame: str) -> None:
            ws.send(frame)
            answer = _answer(ws)
            assert answer["topic"] in ("settings", "error"), answer
            if answer["topic"] == "error":
                assert answer["detail"].startswith("not understood: ") and "Traceback" not in answer["detail"]

        send()
        # still the same, working socket; devices too, since a random frame may have set a filter
        ws.send(json.dumps({"state_hz": 5, "devices": None}))
        assert _answer(ws) == {"topic": "settings", "state_hz": 5.0, "devices": None}
    finally:
        ws.close()


@pytest.mark.parametrize("frame, code", [(b"\x00\xff binary", 1003), ("x" * (MAX_MESSAGE_CHARS + 1), 1009)])
def test_a_binary_or_oversized_frame_closes_the_socket_with_a_clear_code(live, frame, code) -> None:
    ws = live()
    ws.send(frame)
    with pytest.raises(ConnectionClosed) as closed:
        ws.recv(timeout=30)
    assert closed.value.rcvd.code == code and closed.value.rcvd.reason
    other = live()  # the server goes on
    other.send(json.dumps({"devices": ["rig-1"]}))
    assert _answer(other)["devices"] == ["rig-1"]
    other.close()


def test_broken_framing_closes_with_a_protocol_error_and_the_server_goes_on(served, live) -> None:
    token = served.token("observer")
    with socket.create_connection(("127.0.0.1", served.port), timeout=30) as raw:
        raw.sendall((f"GET /api/live HTTP/1.1\r\nHost: 127.0.0.1:{served.port}\r\nUpgrade: websocket\r\n"
                     "Connection: Upgrade\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n"
                     f"Sec-WebSocket-Version: 13\r\nAuthorization: Bearer {token}\r\n\r\n").encode())
        head = b""
        while b"\r\n\r\n" not in head:
            head += raw.recv(4096)
        assert head.startswith(b"HTTP/1.1 101"), head
        # an unmasked frame with a reserved opcode (0x3) and RSV bits set: not WebSocket
        raw.sendall(bytes([0xF3, 0x05]) + b"hello")
        received = b""
        while True:
            chunk = raw.recv(4096)
            if not chunk:
                break
            received += chunk
        closes = [i for i in range(len(received) - 3) if received[i] == 0x88]
        assert closes, received
        at = closes[-1]
        assert int.from_bytes(received[at + 2:at + 4], "big") == 1002, received
    ws = live()
    ws.close()
