"""The whole gateway against rehap-sim over TCP: `rehap gateway` in its own process,
clients and a late monitor in others, everything on 127.0.0.1.

Skipped when no rehap-sim binary is found (conftest.py's ``sim_binary``).
"""

from __future__ import annotations

import json
import subprocess
import sys
import time

import pytest

from rehap_gateway.api.client import GatewayClient, list_devices
from rehap_gateway.api.models import Resume, StartJob
from rehap_gateway.api.zenoh_config import ZenohSettings
from rehap_routines.limits import DEFAULT_LIMITS

from support.processes import stop_process
from test_zenoh_helpers import endpoint, free_port, wait_for


@pytest.fixture
def stack(tmp_path, make_sim):
    sim = make_sim("tcp")  # stopped by make_sim after the test
    zenoh_port = free_port()
    procs: list[subprocess.Popen] = []
    client = None
    try:  # everything started is stopped, whatever fails on the way
        gateway = subprocess.Popen(
            [sys.executable, "-m", "rehap_gateway.cli", "gateway", "--serial", sim.url,
             "--device-id", "sim-rig", "--listen", endpoint(zenoh_port), "--db", str(tmp_path / "gw.db")],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )
        procs.append(gateway)
        client = GatewayClient.open("sim-rig", ZenohSettings.for_client([endpoint(zenoh_port)]), connect_timeout_s=15)
        assert wait_for(lambda: client.present(timeout_s=0.5), timeout_s=15), "the gateway never became present"
        seen = []
        first = client.on_state(seen.append)
        assert wait_for(lambda: len(seen) > 10, timeout_s=15), "no state from the device"
        first.close()
        yield client, zenoh_port, gateway
    finally:
        if client is not None:
            client.close()
        for proc in reversed(procs):
            stop_process(proc)


def test_state_flows_at_the_report_rate_and_commands_get_typed_replies(stack) -> None:
    client, _, _ = stack
    assert "sim-rig" in list_devices(client.session)
    states = []
    client.on_state(states.append)
    time.sleep(2.0)
    n = len(states)
    assert 150 <= n <= 230, f"{n} states in 2 s"
    seqs = [s.seq for s in states]
    assert seqs == sorted(seqs)
    refused = client.command(Resume(), timeout_s=5)
    assert refused.status == "refused" and refused.reason
    too_fast = client.command(StartJob(routine="t0.5a40b40", limits=DEFAULT_LIMITS), timeout_s=5)
    assert too_fast.refusal == "routine_error" and "too fast" in too_fast.reason


def test_a_monitor_joining_mid_run_gets_the_earlier_part_by_backfill_with_no_gap(stack) -> None:
    # --since 0: everything the gateway recorded, then live. (The default
    # backfill, from the current job's start, is covered against a fake
    # service in test_monitor.py; here the job's outcome is the device's.)
    client, zenoh_port, _ = stack
    reply = client.command(StartJob(routine="t4a10b10\nt4a0b0", limits=DEFAULT_LIMITS, job_id="sim-job"), timeout_s=5)
    assert reply.accepted, reply.reason
    time.sleep(1.5)  # the run is under way
    monitor = subprocess.run(
        [sys.executable, "-m", "rehap_gateway.cli", "monitor", "sim-rig", "--json", "--duration", "3", "--since", "0",
         "--connect", endpoint(zenoh_port)],
        capture_output=True, text=True, timeout=60,
    )
    assert monitor.returncode == 0, monitor.stderr
    records = [json.loads(line) for line in monitor.stdout.splitlines()]
    assert not [r for r in records if "gap" in r]
    assert [r["seq"] for r in records] == list(range(1, len(records) + 1))
    backfilled = [r for r in records if not r["live"]]
    assert len(backfilled) > 100 and records[-1]["live"]
    assert any(r.get("kind") == "command" and r.get("command") == "start_job" for r in backfilled)
    assert any(r["topic"] == "job" and r["job_id"] == reply.job_id for r in backfilled)
    progress = [r["progress"] for r in records if r["topic"] == "job"]
    assert progress == sorted(progress)


def test_set_position_through_the_client_re_references_and_the_event_and_state_say_so(stack) -> None:
    client, _, _ = stack
    events, states = [], []
    client.on_event(events.append)
    client.on_state(states.append)
    assert wait_for(lambda: states, timeout_s=5)
    assert states[-1].state == "locked" and states[-1].position_valid is True
    outside = client.set_position(200.0, 0.0, issued_by="therapist-1")
    assert outside.refusal == "out_of_limits" and "envelope" in outside.reason
    reply = client.set_position(3.0, 4.0, issued_by="therapist-1", request_id="p-1")
    assert reply.accepted and reply.request_id == "p-1", reply
    assert reply.detail["position_valid"] is True and abs(reply.detail["femur_deg"] - 3.0) < 0.05
    assert wait_for(lambda: any(e.kind == "position_set" for e in events), timeout_s=5)
    (event,) = [e for e in events if e.kind == "position_set"]
    assert (event.femur_deg, event.tibia_deg) == (3.0, 4.0) and event.seq > 0
    assert any(e.kind == "command" and e.command == "set_position" and e.issued_by == "therapist-1" for e in events)
    assert wait_for(lambda: abs(states[-1].femur.position_deg - 3.0) < 0.05, timeout_s=5)
