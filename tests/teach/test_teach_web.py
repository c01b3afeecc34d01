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
from rehap_webapp.teach.geometry import teach_line
from teach_harness import PATIENT, camera_message, make_web, client_message, server_messages, viser_subprotocol, wait_for

ORIGIN = {"origin": "https://testserver"}
WSS = "wss://testserver/teach"
LIMITS = parse_limits(__import__("json").dumps(PATIENT["limits"]))


@contextmanager
def proxied(client, headers=ORIGIN, url=WSS):
    """The viser WebSocket through the proxy. TestClient cancels the app as the
    socket closes; the proxy's close handshake with viser may still be running
    then, which TestClient reports as CancelledError: that alone is not a failure."""
    session = client.websocket_connect(url, subprotocols=[viser_subprotocol()], headers=dict(headers))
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


def _view_url(state: dict) -> str:
    return f"wss://testserver/teach/v/{state['view']}"


def _scene(teach, state: dict, timeout_s: float = 10):
    """The one viser client drawing the view (it is drawn once viser counts the client connected)."""
    assert wait_for(lambda: len(teach.scenes(state["view"])) == 1, timeout_s), teach.scenes(state["view"])
    return teach.scenes(state["view"])[0]


def _until(ws, kinds_wanted: set[str], timeout_s: float = 10, text: str | None = None) -> list[dict]:
    """The server's messages until each of ``kinds_wanted`` came (and one with ``text`` in it)."""
    seen: list[dict] = []
    deadline = time.monotonic() + timeout_s

    def done() -> bool:
        return kinds_wanted <= {m["type"] for m in seen} and (text is None or any(text in repr(m) for m in seen))

    while not done():
        assert time.monotonic() < deadline, {m["type"] for m in seen}
        seen += server_messages(ws.receive_bytes())
    return seen


def test_a_message_round_trip_through_the_proxy(web, therapist, patient_id) -> None:
    """The browser's side of viser, through /teach/v/<view>: the scene arrives, and a click on
    "Add position" (a GuiUpdateMessage) comes back out as a t line."""
    state = _session(therapist, patient_id)
    teach = web.app.state.teach
    view = teach.views[state["view"]]
    therapist.post("/api/teach/pose", json={"view": state["view"], "femur_deg": 30, "tibia_deg": 60})
    with proxied(therapist, url=_view_url(state)) as ws:
        assert ws.accepted_subprotocol == viser_subprotocol()
        ws.send_bytes(camera_message())
        _until(ws, {"GuiButtonMessage", "TransformControlsMessage"})
        add_uuid = _scene(teach, state).h["add"]._impl.uuid
        ws.send_bytes(client_message("GuiUpdateMessage", uuid=add_uuid, updates={"value": True}))
        assert wait_for(lambda: view.lines_after(state["last_seq"]), 10)
    assert wait_for(lambda: not teach.scenes(state["view"]), 10)  # gone with its client
    lines = therapist.get("/api/teach/lines", params={"view": state["view"], "after": state["last_seq"]}).json()["lines"]
    shortest = math.ceil(trajectory.shortest_duration(60 - 5, 10) * 1000) / 1000  # the knee's 55 deg at 10 deg/s
    assert [line["text"] for line in lines] == [f"t{shortest:g}a30b60"] == ["t14.311a30b60"]


def test_each_client_has_its_own_scene_with_its_patients_leg(web, therapist, patient_id) -> None:
    """Two views (two tabs, two patients): each viser client gets its own nodes, with its own
    patient's link lengths and limit boxes, and a drag in one moves nothing in the other."""
    from rehap_webapp.teach.geometry import wxyz_for

    teach = web.app.state.teach
    tall = therapist.post("/api/patients", json={**PATIENT, "name": "Bo Tall", "identifier": "MRN-0002", "height_m": 1.95,
                                                 "limits": {**PATIENT["limits"], "femur": {**PATIENT["limits"]["femur"], "max_deg": 40}}})
    assert tall.status_code == 201, tall.text
    first, second = _session(therapist, patient_id, ""), _session(therapist, tall.json()["id"], "")
    assert first["view"] != second["view"]
    assert second["link_lengths_m"]["femur"] == pytest.approx(0.245 * 1.95)
    with proxied(therapist, url=_view_url(first)) as one, proxied(therapist, url=_view_url(second)) as two:
        one.send_bytes(camera_message())
        two.send_bytes(camera_message())
        got_one = _until(one, {"GuiButtonMessage", "TransformControlsMessage"}, text="Ana Example")
        got_two = _until(two, {"GuiButtonMessage", "TransformControlsMessage"}, text="Bo Tall")

        def thigh(messages: list[dict]) -> dict:
            return next(m for m in messages if m["type"] == "BoxMessage" and m["name"] == "/leg/femur/thigh")

        # per-client nodes (not viser's broadcast scene), each with its own patient's thigh length
        assert thigh(got_one)["props"]["dimensions"][0] == pytest.approx(0.245 * 1.70)
        assert thigh(got_two)["props"]["dimensions"][0] == pytest.approx(0.245 * 1.95)
        assert not any("Ana Example" in repr(m) for m in got_two) and not any("Bo Tall" in repr(m) for m in got_one)
        scene_one, scene_two = _scene(teach, first), _scene(teach, second)
        assert scene_one.client.client_id != scene_two.client.client_id
        assert scene_two.h["femur_slider"].max == 40 and scene_one.h["femur_slider"].max == 60
        # a drag in the second view, past its patient's 40 deg: the first leg does not move
        name, owner = "/leg/hip_ring", str(scene_two.client.client_id)  # the browser echoes the node's owner
        two.send_bytes(client_message("TransformControlsDragStartMessage", name=name, owner=owner))
        two.send_bytes(client_message("TransformControlsUpdateMessage", name=name, wxyz=wxyz_for("femur", 55),
                                      position=(0.0, 0.0, 0.0), owner=owner))
        two.send_bytes(client_message("TransformControlsDragEndMessage", name=name, owner=owner))
        assert wait_for(lambda: teach.views[second["view"]].pose == Pose(40, 0), 10)
        assert teach.views[first["view"]].pose == Pose(0, 0)
        assert scene_one.h["femur"].wxyz == pytest.approx(wxyz_for("femur", 0))
        assert scene_two.h["femur"].wxyz == pytest.approx(wxyz_for("femur", 40))
    # another therapist cannot reach either view
    other = _another_therapist(web)
    assert other.get("/api/teach/session", params={"view": first["view"]}).status_code == 404
    assert other.get(f"/teach/v/{first['view']}/").status_code == 404
    assert _refused_code(other, _view_url(first), subprotocols=[viser_subprotocol()], headers=dict(ORIGIN)) == 4404


def _another_therapist(web):
    from fastapi.testclient import TestClient

    from rehap_webapp.auth import create_user

    with web.app.state.db.sessions() as db:
        create_user(db, "therapist2", "therapist", "another-long-password")
        db.commit()
    client = TestClient(web.app, base_url="https://testserver")
    reply = client.post("/api/auth/login", json={"username": "therapist2", "password": "another-long-password"})
    assert reply.status_code == 200, reply.text
    client.headers["X-CSRF-Token"] = reply.json()["csrf_token"]
    return client


def test_a_client_without_a_view_sees_no_leg_to_teach(web, therapist, patient_id) -> None:
    _session(therapist, patient_id)
    with proxied(therapist) as ws:
        ws.send_bytes(camera_message())
        got = _until(ws, {"GuiMarkdownMessage"}, text="open teach mode from the console")
        assert "GuiButtonMessage" not in {m["type"] for m in got} and not any("Ana Example" in repr(m) for m in got)


def test_dragging_a_ring_past_a_limit_stops_the_leg_at_the_limit(web, therapist, patient_id) -> None:
    from rehap_webapp.teach.geometry import wxyz_for

    state = _session(therapist, patient_id, "")
    teach = web.app.state.teach
    view = teach.views[state["view"]]
    with proxied(therapist, url=_view_url(state)) as ws:
        ws.send_bytes(camera_message())
        _until(ws, {"TransformControlsMessage"})
        name, owner = "/leg/hip_ring", str(_scene(teach, state).client.client_id)  # the browser echoes the node's owner
        ws.send_bytes(client_message("TransformControlsDragStartMessage", name=name, owner=owner))
        for angle in (20, 45, 70, 95):  # the patient's femur stops at 60
            ws.send_bytes(client_message("TransformControlsUpdateMessage", name=name, wxyz=wxyz_for("femur", angle),
                                         position=(0.0, 0.0, 0.0), owner=owner))
        ws.send_bytes(client_message("TransformControlsDragEndMessage", name=name, owner=owner))
        assert wait_for(lambda: view.pose == Pose(60, 0), 10), view.pose
        # knee ring below its range: the knee stays at its minimum
        name = "/leg/femur/knee_ring"
        ws.send_bytes(client_message("TransformControlsUpdateMessage", name=name, wxyz=wxyz_for("tibia", -30),
                                     position=(0.0, 0.0, 0.0), owner=owner))
        ws.send_bytes(client_message("TransformControlsUpdateMessage", name=name, wxyz=wxyz_for("tibia", 40),
                                     position=(0.0, 0.0, 0.0), owner=owner))
        assert wait_for(lambda: view.pose == Pose(60, 40), 10), view.pose
        assert _scene(teach, state).h["hip_ring"].wxyz == pytest.approx(wxyz_for("femur", 60))  # snapped back


def test_the_share_tunnel_is_refused_by_the_proxy_and_by_viser(web, therapist, patient_id) -> None:
    import viser
    from websockets.sync.client import connect

    state = _session(therapist, patient_id)
    teach = web.app.state.teach
    view = teach.views[state["view"]]
    therapist.post("/api/teach/pose", json={"view": state["view"], "femur_deg": 30, "tibia_deg": 60})
    with proxied(therapist, url=_view_url(state)) as ws:
        ws.send_bytes(camera_message())
        _until(ws, {"GuiButtonMessage"})
        ws.send_bytes(client_message("ShareUrlRequest"))
        ws.send_bytes(client_message("ShareUrlDisconnect"))
        ws.send_bytes(client_message("GuiUpdateMessage", uuid=_scene(teach, state).h["add"]._impl.uuid,
                                     updates={"value": True}))
        assert wait_for(lambda: view.lines, 10)  # a message sent after them went through: they were dropped, not queued
    assert teach.refused_by_proxy == 2 and teach.refused_by_server == 0
    # behind the proxy, viser itself refuses too (defence in depth): straight to its port, as only the proxy can
    with connect(f"ws://127.0.0.1:{teach.port}/", subprotocols=[viser_subprotocol()], proxy=None) as direct:
        direct.send(client_message("ShareUrlRequest"))
        assert wait_for(lambda: teach.refused_by_server == 1, 10)
    assert teach._server._share_tunnel is None
    assert teach._server.request_share_url() is None and teach.refused_by_server == 2
    assert viser.ViserServer.request_share_url is not teach._server.request_share_url


@contextmanager
def _teaching_socket(tmp_path, **settings):
    """A webapp of its own (``settings``), a therapist's view, and its viser socket through the proxy,
    with a long replay playing so that viser sends frames all along (a test reading them never blocks)."""
    web = make_web(tmp_path, zenoh=None, **settings)
    try:
        therapist = web.client("therapist")
        state = _session(therapist, therapist.post("/api/patients", json=PATIENT).json()["id"], "t100a50b50\n")
        with proxied(therapist, url=_view_url(state)) as ws:
            ws.send_bytes(camera_message())
            _until(ws, {"GuiButtonMessage"})
            assert therapist.post("/api/teach/replay", json={"view": state["view"]}).status_code == 200
            yield web, therapist, state, ws
    finally:
        web.close()


def _close_code(ws, timeout_s: float = 15) -> int:
    """The code the proxy closes ``ws`` with, reading (and dropping) viser's frames until then."""
    deadline = time.monotonic() + timeout_s
    try:
        while time.monotonic() < deadline:
            ws.receive_bytes()
    except WebSocketDisconnect as closed:
        return closed.code
    pytest.fail(f"the socket was still open {timeout_s} s later")


def test_an_open_teach_socket_is_closed_after_logout_and_a_new_one_refused(tmp_path) -> None:
    """ws_recheck_s is short here: the periodic re-check closes an idle socket once the session is gone."""
    with _teaching_socket(tmp_path / "recheck", ws_recheck_s=0.5) as (web, therapist, state, ws):
        cookie = therapist.cookies.get("rehap_session")
        assert therapist.post("/api/auth/logout").status_code == 204
        assert _close_code(ws) == 4401
        therapist.cookies.set("rehap_session", cookie)  # the logged-out session's cookie, sent again
        assert _refused_code(therapist, _view_url(state), subprotocols=[viser_subprotocol()],
                             headers=dict(ORIGIN)) == 4401


def test_an_expired_session_closes_the_socket_on_its_next_frame(tmp_path) -> None:
    """ws_recheck_s stays long: the browser's next frame after RECHECK_ON_FRAME_S finds the session expired."""
    from sqlalchemy import update

    from rehap_webapp.db.models import WebSession
    from rehap_webapp.teach.proxy import RECHECK_ON_FRAME_S

    with _teaching_socket(tmp_path / "expiry", ws_recheck_s=30) as (web, _therapist, _state, ws):
        with web.app.state.db.sessions() as db:
            db.execute(update(WebSession).values(expires_s=time.time() - 1))
            db.commit()
        time.sleep(RECHECK_ON_FRAME_S + 0.2)
        ws.send_bytes(camera_message())
        assert _close_code(ws) == 4401


def test_the_console_flow(web, therapist, patient_id) -> None:
    state = _session(therapist, patient_id)
    view_id = state["view"]
    assert state["routine_ok"] and state["pose"] == {"femur_deg": 10.0, "tibia_deg": 5.0}
    assert state["link_lengths_m"] == {"femur": pytest.approx(0.245 * 1.70), "tibia": pytest.approx(0.285 * 1.70)}
    assert state["url"] == f"/teach/v/{view_id}/"
    assert therapist.get(state["url"]).status_code == 200
    # a long poll on the webapp's loop, woken from viser's side by call_soon_threadsafe
    polled: dict = {}
    poller = threading.Thread(target=lambda: polled.update(
        therapist.get("/api/teach/lines", params={"view": view_id, "after": state["last_seq"], "wait_s": 10}).json()))
    poller.start()
    time.sleep(0.3)
    moved = therapist.post("/api/teach/pose", json={"view": view_id, "femur_deg": 80, "tibia_deg": 45}).json()
    assert moved == {"pose": {"femur_deg": 60.0, "tibia_deg": 45.0}, "clamped": True}
    first = therapist.post("/api/teach/add", json={"view": view_id})
    assert first.status_code == 201, first.text
    poller.join(15)
    assert [line["text"] for line in polled["lines"]] == [first.json()["text"]]
    assert therapist.post("/api/teach/add", json={"view": view_id}).status_code == 409  # no move since
    therapist.post("/api/teach/pose", json={"view": view_id, "femur_deg": 20, "tibia_deg": 80})
    second = therapist.post("/api/teach/add", json={"view": view_id}).json()
    text = "t10a10b5\n" + first.json()["text"] + "\n" + second["text"] + "\n"
    check(text, "taught", LIMITS, Pose(0, 0))  # the taught lines respect the patient's limits from where they start
    after = therapist.get("/api/teach/session", params={"view": view_id}).json()
    assert after["carbon_copies"] == [{"femur_deg": 20.0, "tibia_deg": 80.0}, {"femur_deg": 60.0, "tibia_deg": 45.0}]
    bad = therapist.post("/api/teach/replay", json={"view": view_id, "routine_text": "t1a50\n"})
    assert bad.status_code == 422 and "too fast" in bad.text
    # the same view again (the console's tab re-selects a patient): its lines go on from where they were
    again = therapist.post("/api/teach/session", json={"patient_id": patient_id, "view": view_id}).json()
    assert again["view"] == view_id and again["last_seq"] == second["seq"]
    assert therapist.post("/api/teach/add", json={"view": "no-such-view"}).status_code == 404
    assert therapist.post("/api/teach/session", json={"patient_id": patient_id, "view": "no-such-view"}).status_code == 404


def test_views_are_bounded_per_user(web, therapist, patient_id) -> None:
    from rehap_webapp.teach.server import MAX_VIEWS_PER_OWNER

    views = [_session(therapist, patient_id, "")["view"] for _ in range(MAX_VIEWS_PER_OWNER + 1)]
    assert therapist.get("/api/teach/session", params={"view": views[0]}).status_code == 404  # the oldest went
    assert therapist.get("/api/teach/session", params={"view": views[-1]}).status_code == 200
    assert len(web.app.state.teach.views) == MAX_VIEWS_PER_OWNER


def test_replay_shows_rehap_routines_poses(web, therapist, patient_id) -> None:
    state = _session(therapist, patient_id)
    text = "t8a20b30\nd0.5\nt6a5b10\n"
    teach = web.app.state.teach
    view = teach.views[state["view"]]
    with proxied(therapist, url=_view_url(state)) as ws:  # a client drawing it: replays animate only what is seen
        ws.send_bytes(camera_message())
        _until(ws, {"GuiButtonMessage"})
        scene = _scene(teach, state)
        reply = therapist.post("/api/teach/replay", json={"view": state["view"], "routine_text": text, "speed": 10})
        assert reply.status_code == 200, reply.text
        assert wait_for(lambda: view.state()["replay"]["done"], 10)
        compiled = check(text, "replay", LIMITS, Pose(0, 0))
        trace = view.replay_trace()
        assert len(trace) > 10 and trace[-1][0] == compiled.duration_s
        assert all(pose == compiled.pose_at(t) for t, pose in trace)
        assert any(0 < t < compiled.duration_s and pose not in (compiled.start, compiled.end) for t, pose in trace)
        times = [t for t, _ in trace]
        assert times == sorted(times)
        from rehap_webapp.teach.geometry import angle_from_wxyz

        # when it ends, the leg is back where the therapist left it; the next line starts at the routine's end
        assert angle_from_wxyz("femur", scene.h["femur"].wxyz) == pytest.approx(view.pose.femur_deg)
        assert view.state()["from_pose"] == {"femur_deg": compiled.end.femur_deg, "tibia_deg": compiled.end.tibia_deg}


def test_an_editor_text_older_than_a_taught_line_does_not_move_where_the_next_starts(web, therapist, patient_id) -> None:
    """The console posts its editor's text after each change (debounced); one taken before the
    newest taught line reached the editor can arrive after that line was taught. The next line
    still starts where the newest taught line ends (CI once saw it start from the one before)."""
    view_id = _session(therapist, patient_id)["view"]
    lines = []
    for femur, tibia in ((20, 30), (50, 10)):
        therapist.post("/api/teach/pose", json={"view": view_id, "femur_deg": femur, "tibia_deg": tibia})
        lines.append(therapist.post("/api/teach/add", json={"view": view_id}).json())
    stale = "t10a10b5\n" + lines[0]["text"] + "\n"  # the editor's text before the second line came
    assert therapist.post("/api/teach/routine", json={"view": view_id, "routine_text": stale,
                                                      "taught_through": lines[0]["seq"]}).status_code == 200
    therapist.post("/api/teach/pose", json={"view": view_id, "femur_deg": 35, "tibia_deg": 60})
    third = therapist.post("/api/teach/add", json={"view": view_id}).json()
    text = "t10a10b5\n" + "\n".join(line["text"] for line in (*lines, third)) + "\n"
    taught = check(text, "taught", LIMITS, Pose(0, 0))
    assert third["text"] == teach_line(Pose(50, 10), Pose(35, 60), LIMITS).text and taught.end == Pose(35, 60)
    # an up-to-date text (or one without taught_through: the editor's own edits) moves it to its end
    therapist.post("/api/teach/routine", json={"view": view_id, "routine_text": "t10a10b5\n",
                                               "taught_through": third["seq"]})
    therapist.post("/api/teach/pose", json={"view": view_id, "femur_deg": 30, "tibia_deg": 20})
    fourth = therapist.post("/api/teach/add", json={"view": view_id}).json()
    assert fourth["text"] == teach_line(Pose(10, 5), Pose(30, 20), LIMITS).text
