"""Job ids are never reused (across gateway restarts too), a hold / resume /
cancel that names a job acts on that job only, and a follower given
``after_seq`` backfills even when nothing live comes.

The real ``rehap gateway`` in its own process against rehap-sim over TCP
(127.0.0.1), except the last test, which uses the in-process rig.
"""

from __future__ import annotations

import subprocess
import sys
import time

import pytest

from rehap_gateway.api.client import GatewayClient
from rehap_gateway.api.models import Cancel, ClearFault, Hold, Resume, StartJob
from rehap_gateway.api.zenoh_config import ZenohSettings

from conftest import LIMITS, LONG_ROUTINE, ROUTINE
from support.processes import stop_process
from test_zenoh_helpers import DEVICE, Rig, endpoint, free_port, make_state, rig, wait_for, wait_subscribed  # noqa: F401


def _start_gateway(sim_url: str, port: int, db: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "rehap_gateway.cli", "gateway", "--serial", sim_url, "--device-id", "sim-ids",
         "--listen", endpoint(port), "--db", db], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def _ready(client: GatewayClient) -> bool:
    """Waits for the device to be startable; a fault latched while no gateway
    spoke to it (the host watchdog of an unlocked device) is cleared."""
    seen: list = []
    sub = client.on_state(seen.append)
    try:
        if not wait_for(lambda: bool(seen), timeout_s=15):
            return False
        if seen[-1].fault is not None:
            assert client.command(ClearFault(fault_code=seen[-1].fault.code), timeout_s=5).accepted
        return wait_for(lambda: seen[-1].state in ("idle", "locked"), timeout_s=15)
    finally:
        sub.close()


def _job(routine: str = ROUTINE, **fields) -> StartJob:
    return StartJob(routine=routine, limits=LIMITS, controller="paper", resistance_sensitivity=0.0, **fields)


def _wait_final(client: GatewayClient, job_id: str) -> None:
    assert wait_for(lambda: (client.job_status(job_id).detail.get("job") or {}).get("state")
                    in ("completed", "cancelled", "failed", "interrupted"), timeout_s=20)


@pytest.fixture
def gateway_process(tmp_path, make_sim):
    sim = make_sim("tcp")
    port = free_port()
    procs = [_start_gateway(sim.url, port, str(tmp_path / "gw.db"))]
    client = GatewayClient.open("sim-ids", ZenohSettings.for_client([endpoint(port)]), connect_timeout_s=15)

    def restart() -> None:
        stop_process(procs[-1])
        procs.append(_start_gateway(sim.url, port, str(tmp_path / "gw.db")))
        assert wait_for(lambda: client.present(timeout_s=0.5), timeout_s=20)
        assert _ready(client)

    try:
        assert wait_for(lambda: client.present(timeout_s=0.5), timeout_s=20) and _ready(client)
        yield client, restart
    finally:
        client.close()
        for proc in procs:
            stop_process(proc)


def test_job_ids_never_repeat_across_a_gateway_restart_and_a_callers_id_is_used(gateway_process) -> None:
    client, restart = gateway_process
    first = client.command(_job(), timeout_s=10)
    assert first.accepted, first
    _wait_final(client, first.job_id)
    restart()
    second = client.command(_job(), timeout_s=10)
    assert second.accepted, second
    assert second.job_id != first.job_id and second.job_id.startswith("job-") and second.job_id != "job-1"
    _wait_final(client, second.job_id)
    # the caller's job id is the job's id, and an id once used is refused
    mine = client.command(_job(job_id="web-0123456789abcdef"), timeout_s=10)
    assert mine.accepted and mine.job_id == "web-0123456789abcdef", mine
    _wait_final(client, mine.job_id)
    again = client.command(_job(job_id="web-0123456789abcdef"), timeout_s=10)
    assert not again.accepted and again.refusal == "wrong_state" and "already used" in again.reason


def test_hold_resume_cancel_naming_another_job_are_refused_and_leave_the_job_alone(gateway_process) -> None:
    client, _ = gateway_process
    none = client.command(Hold(job_id="web-gone"), timeout_s=5)
    assert none.refusal == "no_job" and "web-gone" in none.reason
    status = client.job_status("web-gone")
    assert status.accepted and status.job_id is None and status.detail["job"] is None
    # a cancel that came before its start_job (a caller that gave up on the reply) forbids the start
    early = client.command(Cancel(job_id="web-early"), timeout_s=5)
    assert early.refusal == "no_job"
    late = client.command(_job(job_id="web-early"), timeout_s=10)
    assert late.refusal == "wrong_state" and "cancelled before it started" in late.reason
    started = client.command(_job(LONG_ROUTINE, job_id="web-long-1"), timeout_s=10)
    assert started.accepted, started
    assert wait_for(lambda: client.job_status("web-long-1").detail["job"]["state"] == "running", timeout_s=10)
    for command in (Hold(job_id="web-other"), Resume(job_id="web-other"), Cancel(job_id="web-other")):
        reply = client.command(command, timeout_s=5)
        assert reply.refusal == "wrong_state" and "web-long-1" in reply.reason and reply.job_id == "web-long-1", reply
    time.sleep(0.3)
    assert client.job_status("web-long-1").detail["job"]["state"] == "running", client.job_status("web-long-1")  # untouched
    held = client.command(Hold(job_id="web-long-1"), timeout_s=5)
    assert held.accepted and held.job_id == "web-long-1", held
    cancelled = client.command(Cancel(job_id="web-long-1"), timeout_s=5)
    assert cancelled.accepted, cancelled
    _wait_final(client, "web-long-1")
    assert client.job_status("web-long-1").detail["job"]["state"] == "cancelled"


def test_a_follower_after_a_seq_backfills_even_when_nothing_comes_live(rig: Rig) -> None:
    for i in range(20):
        rig.emit(make_state(i))
    assert wait_for(lambda: rig.recorder.last_seq == 20)
    client = GatewayClient(rig.client_session(), DEVICE)
    got: list = []
    follower = client.follow(lambda record, live: got.append(record.seq), after_seq=5, first_message_timeout_s=0.5)
    wait_subscribed(rig)
    assert wait_for(lambda: got == list(range(6, 21)), timeout_s=5), got  # nothing live was published
    rig.emit(make_state(21))
    assert wait_for(lambda: got[-1:] == [21], timeout_s=5)
    follower.close()
    assert got == list(range(6, 22)) and follower.gaps == []
