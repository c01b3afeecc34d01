"""Teach mode with the real viser server behind the real webapp (TestClient):
who may reach /teach/ (HTTP and WebSocket), the proxied page, a message
round-trip through the proxy, the share tunnel refused at both layers, viser
on 127.0.0.1 only, the /api/teach flow, and replays with rehap_routines' math."""

from __future__ import annotations

import math
from concurrent.futures import CancelledError
from contextlib import contextmanager, suppress
import socket
import threading
import time

import pytest
from starlette.websockets import WebSocketDisconnect

from rehap_routines import Pose, check, parse_limits, trajectory
from conftest import PATIENT, camera_message, client_message, server_messages, viser_subprotocol, wait_for

ORIGIN = {"origin": "https://testserver"}
WSS = "wss://testserver/teach"
LIMITS = parse_limits(__import__("json").dumps(PATIENT["limits"]))


@contextmanager
def proxied(client, headers=ORIGIN):
    """The viser WebSocket through the proxy. TestClient cancels the app as the
    socket closes; the proxy's close handshake with viser may still be running
    then, which TestClient reports as CancelledError: that alone is not a failure."""
    session = client.websocket_connect(WSS, subprotocols=[viser_subprotocol()], headers=dict(headers))
    ws = session.__enter__()
    try:
        yield ws
    except BaseException as exc:
        with suppress(BaseException):
            session.__exit__(type(exc), exc, exc.__traceback__)
        raise
    with suppress(CancelledError):
        session.__exit__(None, None, None)


def _refused_code(client, url: str, **kwargs) -> int:
    with pytest.raises(WebSocketDisconnect) as closed:
        with client.websocket_connect(url, **kwargs) as ws:
            ws.receive_bytes()
    return closed.value.code


def test_teach_is_refused_without_the_therapist_role(web) -> None:
    assert web.anon.get("/teach/").status_code == 401
    assert web.anon.post("/api/teach/add").status_code == 401
    for role in ("observer", "admin"):
        client = web.client(role)
        assert client.get("/teach/").status_code == 403
        assert client.get("/api/teach/lines").status_code == 403
        assert _refused_code(client, WSS, subprotocols=[viser_subprotocol()], headers=dict(ORIGIN)) == 4403
    assert _refused_code(web.anon, WSS, subprotocols=[viser_subprotocol()], headers=dict(ORIGIN)) == 4401
    assert not web.app.state.teach.started  # nobody refused got as far as starting viser


def test_a_cookie_websocket_needs_this_sites_origin(therapist) -> None:
    assert _refused_code(therapist, WSS, subprotocols=[viser_subprotocol()]) == 4403
    assert _refused_code(therapist, WSS, subprotocols=[viser_subprotocol()],
                         headers={"origin": "https://evil.example"}) == 4403


def test_the_proxied_page_loads_for_a_therapist(therapist) -> None:
    reply = therapist.get("/teach/")
    assert reply.status_code == 200
    assert reply.headers["content-type"].startswith("text/html")
    assert "<title>Viser</title>" in reply.text
    assert reply.headers["x-frame-options"] == "SAMEORIGIN"
    assert therapist.get("/teach/no-such-file.js").status_code == 404
    assert therapist.get("/teach", follow_redirects=False).headers["location"] == "/teach/"


def test_viser_listens_on_loopback_only(web, therapist) -> None:
    therapist.get("/teach/")
    port = web.app.state.teach.port
    listening = set()
    with open("/proc/net/tcp") as table:
        for row in table.readlines()[1:]:
            local, state = row.split()[1], row.split()[3]
            address, hex_port = local.split(":")
            if int(hex_port, 16) == port and state == "0A":  # LISTEN
                listening.add(address)
    assert listening == {"0100007F"}, listening  # 127.0.0.1, not 0.0.0.0
    with socket.socket() as s:  # another loopback address reaches a 0.0.0.0 listener, not a 127.0.0.1 one
        s.settimeout(2)
        assert s.connect_ex(("127.0.0.2", port)) != 0


def _session(therapist, patient_id: int, text: str = "t10a10b5\n") -> dict:
    reply = therapist.post("/api/teach/session", json={"patient_id": patient_id, "routine_text": text})
    assert reply.status_code == 200, reply.text
    return reply.json()


def test_a_message_round_trip_through_the_proxy(web, therapist, patient_id) -> None:
    """The browser's side of viser, through /teach: the scene arrives, and a click on
    "Add position" (a GuiUpdateMessage) comes back out as a t line."""
    state = _session(therapist, patient_id)
    teach = web.app.state.teach
    therapist.post("/api/teach/pose", json={"femur_deg": 30, "tibia_deg": 60})
    with proxied(therapist) as ws:
        assert ws.accepted_subprotocol == viser_subprotocol()
        ws.send_bytes(camera_message())
        kinds: set[str] = set()
        deadline = time.monotonic() + 10
        while "GuiButtonMessage" not in kinds or "TransformControlsMessage" not in kinds:
            assert time.monotonic() < deadline, kinds
            kinds |= {m["type"] for m in server_messages(ws.receive_bytes())}
        add_uuid = teach._h["add"]._impl.uuid
        ws.send_bytes(client_message("GuiUpdateMessage", uuid=add_uuid, updates={"value": True}))
        assert wait_for(lambda: teach.lines_after(state["last_seq"]), 10)
    lines = therapist.get("/api/teach/lines", params={"after": state["last_seq"]}).json()["lines"]
    shortest = math.ceil(trajectory.shortest_duration(60 - 5, 10) * 1000) / 1000  # the knee's 55 deg at 10 deg/s
    assert [line["text"] for line in lines] == [f"t{shortest:g}a30b60"] == ["t14.311a30b60"]


def test_dragging_a_ring_past_a_limit_stops_the_leg_at_the_limit(web, therapist, patient_id) -> None:
    from rehap_webapp.teach.geometry import wxyz_for

    _session(therapist, patient_id, "")
    teach = web.app.state.teach
    with proxied(therapist) as ws:
        ws.send_bytes(camera_message())
        ws.receive_bytes()
        name = "/leg/hip_ring"
        ws.send_bytes(client_message("TransformControlsDragStartMessage", name=name))
        for angle in (20, 45, 70, 95):  # the patient's femur stops at 60
            ws.send_bytes(client_message("TransformControlsUpdateMessage", name=name, wxyz=wxyz_for("femur", angle),
                                         position=(0.0, 0.0, 0.0)))
        ws.send_bytes(client_message("TransformControlsDragEndMessage", name=name))
        assert wait_for(lambda: teach.pose == Pose(60, 0), 10), teach.pose
        # knee ring below its range: the knee stays at its minimum
        name = "/leg/femur/knee_ring"
        ws.send_bytes(client_message("TransformControlsUpdateMessage", name=name, wxyz=wxyz_for("tibia", -30),
                                     position=(0.0, 0.0, 0.0)))
        ws.send_bytes(client_message("TransformControlsUpdateMessage", name=name, wxyz=wxyz_for("tibia", 40),
                                     position=(0.0, 0.0, 0.0)))
        assert wait_for(lambda: teach.pose == Pose(60, 40), 10), teach.pose
    assert teach._h["hip_ring"].wxyz == pytest.approx(wxyz_for("femur", 60))  # the ring snapped back to the limit


def test_the_share_tunnel_is_refused_by_the_proxy_and_by_viser(web, therapist, patient_id) -> None:
    import viser
    from websockets.sync.client import connect

    _session(therapist, patient_id)
    teach = web.app.state.teach
    therapist.post("/api/teach/pose", json={"femur_deg": 30, "tibia_deg": 60})
    with proxied(therapist) as ws:
        ws.send_bytes(camera_message())
        ws.receive_bytes()
        ws.send_bytes(client_message("ShareUrlRequest"))
        ws.send_bytes(client_message("ShareUrlDisconnect"))
        ws.send_bytes(client_message("GuiUpdateMessage", uuid=teach._h["add"]._impl.uuid, updates={"value": True}))
        assert wait_for(lambda: teach.lines, 10)  # a message sent after them went through: they were dropped, not queued
    assert teach.refused_by_proxy == 2 and teach.refused_by_server == 0
    # behind the proxy, viser itself refuses too (defence in depth): straight to its port, as only the proxy can
    with connect(f"ws://127.0.0.1:{teach.port}/", subprotocols=[viser_subprotocol()], proxy=None) as direct:
        direct.send(client_message("ShareUrlRequest"))
        assert wait_for(lambda: teach.refused_by_server == 1, 10)
    assert teach._server._share_tunnel is None
    assert teach._server.request_share_url() is None and teach.refused_by_server == 2
    assert viser.ViserServer.request_share_url is not teach._server.request_share_url


def test_the_console_flow(web, therapist, patient_id) -> None:
    state = _session(therapist, patient_id)
    assert state["routine_ok"] and state["pose"] == {"femur_deg": 10.0, "tibia_deg": 5.0}
    assert state["link_lengths_m"] == {"femur": pytest.approx(0.245 * 1.70), "tibia": pytest.approx(0.285 * 1.70)}
    # a long poll on the webapp's loop, woken from viser's side by call_soon_threadsafe
    polled: dict = {}
    poller = threading.Thread(target=lambda: polled.update(
        therapist.get("/api/teach/lines", params={"after": state["last_seq"], "wait_s": 10}).json()))
    poller.start()
    time.sleep(0.3)
    moved = therapist.post("/api/teach/pose", json={"femur_deg": 80, "tibia_deg": 45}).json()
    assert moved == {"pose": {"femur_deg": 60.0, "tibia_deg": 45.0}, "clamped": True}
    first = therapist.post("/api/teach/add")
    assert first.status_code == 201, first.text
    poller.join(15)
    assert [line["text"] for line in polled["lines"]] == [first.json()["text"]]
    assert therapist.post("/api/teach/add").status_code == 409  # no move since
    therapist.post("/api/teach/pose", json={"femur_deg": 20, "tibia_deg": 80})
    second = therapist.post("/api/teach/add").json()
    text = "t10a10b5\n" + first.json()["text"] + "\n" + second["text"] + "\n"
    check(text, "taught", LIMITS, Pose(0, 0))  # the taught lines respect the patient's limits from where they start
    after = therapist.get("/api/teach/session").json()
    assert after["carbon_copies"] == [{"femur_deg": 20.0, "tibia_deg": 80.0}, {"femur_deg": 60.0, "tibia_deg": 45.0}]
    assert web.app.state.teach._h["ghosts"][1]["root"].visible
    bad = therapist.post("/api/teach/replay", json={"routine_text": "t1a50\n"})
    assert bad.status_code == 422 and "too fast" in bad.text


def test_replay_shows_rehap_routines_poses(web, therapist, patient_id) -> None:
    _session(therapist, patient_id)
    text = "t8a20b30\nd0.5\nt6a5b10\n"
    reply = therapist.post("/api/teach/replay", json={"routine_text": text, "speed": 10})
    assert reply.status_code == 200, reply.text
    teach = web.app.state.teach
    assert wait_for(lambda: teach.state()["replay"]["done"], 10)
    compiled = check(text, "replay", LIMITS, Pose(0, 0))
    trace = teach.replay_trace()
    assert len(trace) > 10 and trace[-1][0] == compiled.duration_s
    assert all(pose == compiled.pose_at(t) for t, pose in trace)
    assert any(0 < t < compiled.duration_s and pose not in (compiled.start, compiled.end) for t, pose in trace)
    times = [t for t, _ in trace]
    assert times == sorted(times)
    from rehap_webapp.teach.geometry import angle_from_wxyz

    # when it ends, the leg is back where the therapist left it; the next line starts at the routine's end
    assert angle_from_wxyz("femur", teach._h["femur"].wxyz) == pytest.approx(teach.pose.femur_deg)
    assert teach.state()["from_pose"] == {"femur_deg": compiled.end.femur_deg, "tibia_deg": compiled.end.tibia_deg}
