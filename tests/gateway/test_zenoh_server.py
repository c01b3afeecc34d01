"""The gateway's Zenoh server, against a fake device service, on real loopback sessions."""

from __future__ import annotations

import json
import time

from rehap_gateway.api.client import GatewayClient, list_devices, watch_presence
from rehap_gateway.api.models import CommandEvent, Hold, Resume, StartJob, State
from rehap_routines.limits import DEFAULT_LIMITS

from test_zenoh_helpers import DEVICE, Rig, make_progress, make_state, rig, wait_for, wait_subscribed  # noqa: F401


def test_state_reaches_a_subscriber_stamped_with_seq_and_device(rig: Rig) -> None:
    client = GatewayClient(rig.client_session(), DEVICE)
    got: list[State] = []
    client.on_state(got.append)
    wait_subscribed(rig, "state")
    for i in range(20):
        rig.emit(make_state(i))
    assert wait_for(lambda: len(got) == 20)
    assert [s.seq for s in got] == list(range(1, 21))
    assert {s.device_id for s in got} == {DEVICE}
    assert got[5].femur.reference_deg == 5.0
    client.close()


def test_a_state_nobody_subscribes_to_is_recorded_not_put_and_a_subscriber_that_comes_gets_them(rig: Rig) -> None:
    for i in range(5):
        rig.emit(make_state(i))
    assert rig.server.unheard_states == 5
    client = GatewayClient(rig.client_session(), DEVICE)
    got: list[State] = []
    client.on_state(got.append)
    wait_subscribed(rig, "state")
    for i in range(5, 10):
        rig.emit(make_state(i))
    assert wait_for(lambda: len(got) == 5)
    assert [s.seq for s in got] == list(range(6, 11)) and rig.server.unheard_states == 5
    assert len(rig.server.recorder.read(after_seq=0).payloads) == 10, "every state recorded, heard or not"
    client.close()
    assert wait_for(lambda: not rig.server._state_heard), "the last subscriber went"


def test_a_command_gets_a_typed_accepted_reply(rig: Rig) -> None:
    client = GatewayClient(rig.client_session(), DEVICE)
    reply = client.command(StartJob(routine="a10", limits=DEFAULT_LIMITS, job_id="j7", request_id="r1"), timeout_s=3)
    assert reply.accepted and reply.job_id == "j7" and reply.request_id == "r1" and reply.device_id == DEVICE
    assert isinstance(rig.service.received[0], StartJob)
    assert rig.service.received[0].limits == DEFAULT_LIMITS


def test_a_command_out_of_place_is_refused_with_a_reason(rig: Rig) -> None:
    client = GatewayClient(rig.client_session(), DEVICE)
    reply = client.command(Resume(), timeout_s=3)
    assert reply.status == "refused" and reply.refusal == "wrong_state" and "held" in reply.reason
    assert client.command(StartJob(routine="a10", limits=DEFAULT_LIMITS), timeout_s=3).accepted
    second = client.command(StartJob(routine="a10", limits=DEFAULT_LIMITS), timeout_s=3)
    assert second.refusal == "job_active"


def test_a_payload_that_is_not_a_command_is_refused_as_invalid(rig: Rig) -> None:
    session = rig.client_session()
    for payload in (b'{"command": "launch"}', b"not json", b'{"command": "clear_fault"}',
                    b'{"command": "hold", "speed": 3}'):
        replies = list(session.get(f"rehap/{DEVICE}/cmd", payload=payload, timeout=3))
        body = json.loads(replies[0].ok.payload.to_bytes())
        assert body["status"] == "refused" and body["refusal"] == "invalid_request", payload
    assert rig.service.received == []


def test_a_service_that_raises_or_hangs_still_answers(tmp_path) -> None:
    rig = Rig(tmp_path, command_timeout_s=0.3)
    try:
        client = GatewayClient(rig.client_session(), DEVICE)
        rig.service.fail = True
        reply = client.command(Hold(), timeout_s=3)
        assert reply.refusal == "internal_error" and "boom" in reply.reason
        rig.service.fail, rig.service.delay_s = False, 2.0
        started = time.monotonic()
        reply = client.command(Hold(), timeout_s=3)
        assert reply.refusal == "internal_error" and time.monotonic() - started < 1.5
    finally:
        rig.close()


def test_no_gateway_means_a_timeout_refusal_not_a_hang(rig: Rig) -> None:
    client = GatewayClient(rig.client_session(), "nobody-here")
    started = time.monotonic()
    reply = client.command(Hold(), timeout_s=1.0)
    assert reply.refusal == "timeout" and "nobody-here" in reply.reason
    assert time.monotonic() - started < 2.0


def test_every_command_and_its_answer_is_recorded_as_an_event(rig: Rig) -> None:
    client = GatewayClient(rig.client_session(), DEVICE)
    client.command(Hold(issued_by="therapist-1"), timeout_s=3)
    assert wait_for(lambda: rig.recorder.last_seq >= 1)
    record = client.history(after_seq=0).records[0]
    assert isinstance(record, CommandEvent)
    assert (record.command, record.status, record.issued_by) == ("hold", "refused", "therapist-1")


def test_history_returns_recorded_records_after_a_seq_in_pages(rig: Rig) -> None:
    for i in range(50):
        rig.emit(make_state(i, job_id="job-1"))
    rig.emit(make_progress(50, 50, state="completed"))
    client = GatewayClient(rig.client_session(), DEVICE)
    page = client.history(after_seq=10, limit=15)
    assert [r.seq for r in page.records] == list(range(11, 26)) and page.more
    assert page.first_seq == 1 and page.last_seq == 51
    everything = list(client.iter_history(0, page=7))
    assert [r.seq for r in everything] == list(range(1, 52))
    assert everything[-1].topic == "job" and everything[-1].state == "completed"
    only_jobs = client.history(after_seq=0, topics=["job"])
    assert [r.seq for r in only_jobs.records] == [51]


def test_history_accepts_selector_parameters_and_reports_bad_queries(rig: Rig) -> None:
    for i in range(5):
        rig.emit(make_state(i))
    session = rig.client_session()
    reply = list(session.get(f"rehap/{DEVICE}/history?after_seq=3", timeout=3))[0]
    assert [r["seq"] for r in json.loads(reply.ok.payload.to_bytes())["records"]] == [4, 5]
    bad = list(session.get(f"rehap/{DEVICE}/history", payload=b'{"limit": -1}', timeout=3))[0]
    body = json.loads(bad.ok.payload.to_bytes())
    assert body["records"] == [] and "limit" in body["error"]


def test_the_alive_token_shows_presence_and_goes_when_the_server_closes(tmp_path) -> None:
    rig = Rig(tmp_path)
    try:
        session = rig.client_session()
        assert list_devices(session, timeout_s=2) == [DEVICE]
        assert GatewayClient(session, DEVICE).present()
        seen: list[tuple[str, bool]] = []
        watch = watch_presence(session, lambda d, alive: seen.append((d, alive)))
        assert wait_for(lambda: (DEVICE, True) in seen)
        rig.loop.run(rig.server.close())
        assert wait_for(lambda: (DEVICE, False) in seen)
        assert list_devices(session, timeout_s=1) == []
        watch.close()
    finally:
        rig.close()


def test_events_and_job_progress_travel_on_their_own_keys(rig: Rig) -> None:
    session = rig.client_session()
    client = GatewayClient(session, DEVICE)
    jobs, events = [], []
    client.on_job(jobs.append)
    client.on_event(events.append)
    wait_subscribed(rig, "job", "event")
    rig.emit(make_progress(1, 4))
    assert wait_for(lambda: len(jobs) == 1)
    client.command(Hold(), timeout_s=3)
    assert wait_for(lambda: len(events) == 1)
    assert jobs[0].progress == 0.25 and events[0].kind == "command"
    client.close()


def test_the_server_works_without_a_recording_and_says_so(tmp_path) -> None:
    rig = Rig(tmp_path, recorder=False)
    try:
        client = GatewayClient(rig.client_session(), DEVICE)
        got: list[State] = []
        client.on_state(got.append)
        wait_subscribed(rig, "state")
        rig.emit(make_state(1))
        assert wait_for(lambda: len(got) == 1) and got[0].seq == 1
        assert "recording" in client.history(after_seq=0).error
    finally:
        rig.close()


def test_a_stuck_subscriber_never_stalls_the_gateways_publishing(rig: Rig) -> None:
    import threading

    release = threading.Event()
    received = []

    def stuck_callback(sample) -> None:
        release.wait(10)
        received.append(1)

    session = rig.client_session()
    stuck = session.declare_subscriber(f"rehap/{DEVICE}/**", stuck_callback)
    wait_subscribed(rig)
    slowest = 0.0
    try:
        for i in range(3000):  # 30 MB: more than the socket buffers and zenoh's queues hold
            bulky = make_progress(i, 3000)
            bulky.reason = "x" * 10_000
            started = time.perf_counter()
            rig.loop.call(rig.server.publish, bulky)
            slowest = max(slowest, time.perf_counter() - started)
        started = time.perf_counter()
        for i in range(20):
            rig.loop.call(rig.server.publish, make_progress(i, 20))
        events_s = time.perf_counter() - started
    finally:
        release.set()
    time.sleep(1.0)
    stuck.undeclare()
    assert len(received) < 3020  # the subscriber's link really was congested: some were dropped
    assert rig.recorder.last_seq == 3020  # every one recorded, whatever was dropped on the wire
    assert slowest < 0.25 and events_s < 0.5, (slowest, events_s)
