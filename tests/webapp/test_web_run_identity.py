"""Runs and jobs stay matched across lost answers and gateway restarts, against
the real rehap-sim and the real gateway (each in its own process, 127.0.0.1).

The gateway restart is last: the device may latch a fault while no gateway
speaks to it, which the test clears.
"""

from __future__ import annotations

import signal
import subprocess
import time

from sqlalchemy import select

from rehap_gateway.api.client import GatewayClient
from rehap_gateway.api.models import Cancel, ClearFault, StartJob
from rehap_webapp.db.models import AuditEntry, Run

from conftest import PATIENT, SHORT_ROUTINE, device_ready, make_web, wait_for

LONG_ROUTINE = "t1a1b1\nd3\nt1a0.5b0.5\nd3\n"  # 8 s
FINAL = ("completed", "cancelled", "failed", "interrupted")


def _setup(client, routine: str, name: str) -> tuple[int, int]:
    patient = client.post("/api/patients", json=PATIENT).json()["id"]
    routine_id = client.post("/api/routines", json={"name": name, "text": routine}).json()["id"]
    return patient, routine_id


def _start(client, device_id: str, patient: int, routine: int):
    return client.post(f"/api/devices/{device_id}/runs", json={"routine_id": routine, "patient_id": patient,
                                                               "controller": "paper", "resistance_sensitivity": 0.0})


def _state(client, run_id: int) -> dict:
    return client.get(f"/api/runs/{run_id}").json()


def _gateway(stack) -> GatewayClient:
    return GatewayClient.open(stack.device_id, stack.zenoh(), connect_timeout_s=10)


def _audit(web) -> list[tuple[str, str]]:
    with web.app.state.db.sessions() as session:
        return [(e.action, e.outcome) for e in session.scalars(select(AuditEntry).order_by(AuditEntry.id))]


def _fresh(tmp_path, stack, name: str, **settings):
    web = make_web(tmp_path / name, zenoh=stack.zenoh(), **settings)
    assert wait_for(lambda: device_ready(web.client("observer"), stack.device_id), 20), "the device never showed up idle"
    return web


def test_a_start_whose_answer_is_lost_is_cancelled_by_its_job_id_and_the_run_keeps_the_outcome(tmp_path, stack) -> None:
    web = _fresh(tmp_path, stack, "lost", command_timeout_s=0.001)  # no answer comes in time
    try:
        client = web.client("therapist")
        patient, routine = _setup(client, LONG_ROUTINE, "long")
        started = _start(client, stack.device_id, patient, routine)
        assert started.status_code in (502, 504), started.text  # timeout, or Zenoh's own "Timeout" error
        run_id, job_id = started.json()["run_id"], started.json()["job_id"]
        assert job_id.startswith("web-")
        assert _audit(web)[:2] == [("start_job", "unanswered"), ("cancel", _audit(web)[1][1])]
        assert wait_for(lambda: _state(client, run_id)["state"] in FINAL, 15)
        run = _state(client, run_id)
        # cancelled before it moved (the cancel came after the job was made), or failed: never started
        assert run["state"] in ("cancelled", "failed") and run["progress"] == 0.0, run
        with _gateway(stack) as gateway:
            status = gateway.job_status(job_id)
            assert status.job_id is None  # nothing runs
            assert status.detail["job"] is None or status.detail["job"]["state"] == "cancelled"
            assert wait_for(lambda: gateway.job_status().job_id is None, 5)
    finally:
        web.close()


def test_a_job_with_no_run_is_flagged_and_a_hold_for_another_job_never_reaches_it(tmp_path, stack) -> None:
    web = _fresh(tmp_path, stack, "flag")
    try:
        client = web.client("therapist")
        patient, routine = _setup(client, SHORT_ROUTINE, "short")
        with _gateway(stack) as gateway:
            limits = client.get(f"/api/patients/{patient}").json()["limits"]
            reply = gateway.command(StartJob(routine=LONG_ROUTINE, limits=limits, controller="paper",
                                             resistance_sensitivity=0.0, issued_by="someone else"), timeout_s=5)
            assert reply.accepted, reply
            assert wait_for(lambda: client.get(f"/api/devices/{stack.device_id}").json()["unknown_job"] == reply.job_id, 5)
            # a run row of ours whose job is not the one running (the hub's view of the job not known yet)
            with web.app.state.db.sessions() as session:
                ours = Run(job_id="web-not-running", device_id=stack.device_id, patient_id=patient, routine_id=routine,
                           routine_version=1, controller="paper", limits=limits, state="running", progress=0.0,
                           planned_s=1.0, segments_total=1, created_by="therapist", created_s=time.time(), gaps=[])
                session.add(ours)
                session.commit()
                ours_id = ours.id
            web.app.state.hub.view(stack.device_id).job_record = None
            held = client.post(f"/api/runs/{ours_id}/hold")
            assert held.status_code == 409 and reply.job_id in held.json()["detail"], held.text
            time.sleep(0.3)
            assert gateway.job_status(reply.job_id).detail["job"]["state"] == "running"  # never held
            assert gateway.command(Cancel(job_id=reply.job_id), timeout_s=5).accepted
            assert wait_for(lambda: gateway.job_status().job_id is None, 5)
    finally:
        web.close()


def _restart_gateway(stack) -> None:
    """SIGKILL the gateway (mid-run) and start it again as it was started (same recording)."""
    old = stack.procs[1]
    old.send_signal(signal.SIGKILL)
    old.wait(5)
    stack.procs[1] = subprocess.Popen(old.args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def test_after_a_gateway_restart_its_lost_job_is_interrupted_and_new_runs_get_new_job_ids(tmp_path, stack) -> None:
    web = _fresh(tmp_path, stack, "restart")
    web.app.state.recorder.reconcile_min_age_s = 0.0
    try:
        client = web.client("therapist")
        patient, routine = _setup(client, LONG_ROUTINE, "long")
        first = _start(client, stack.device_id, patient, routine)
        assert first.status_code == 201, first.text
        first = first.json()
        assert wait_for(lambda: _state(client, first["id"])["state"] == "running", 10)
        _restart_gateway(stack)
        assert wait_for(lambda: _state(client, first["id"])["state"] == "interrupted", 30), _state(client, first["id"])
        run = _state(client, first["id"])
        assert "no longer runs job" in run["reason"] and "nothing was restarted" in run["reason"]
        assert client.post(f"/api/runs/{first['id']}/hold").status_code == 409
        with _gateway(stack) as gateway:  # the device may have latched a fault while no gateway spoke to it
            seen: list = []
            gateway.on_state(seen.append)
            assert wait_for(lambda: bool(seen), 20)
            if seen[-1].fault is not None:
                assert gateway.command(ClearFault(fault_code=seen[-1].fault.code), timeout_s=5).accepted
            assert wait_for(lambda: seen[-1].state in ("idle", "locked"), 10)
        second = _start(client, stack.device_id, patient, routine)
        assert second.status_code == 201, second.text
        second = second.json()
        assert second["job_id"] != first["job_id"] and second["id"] != first["id"]
        assert wait_for(lambda: _state(client, second["id"])["state"] == "running", 10)
        assert _state(client, first["id"])["state"] == "interrupted"  # the new job never attaches to the old run
        assert client.post(f"/api/runs/{second['id']}/cancel").status_code == 200
        assert wait_for(lambda: _state(client, second["id"])["state"] == "cancelled", 10)
        assert [a for a in _audit(web) if a[0] == "start_job"] == [("start_job", "accepted")] * 2
    finally:
        web.close()
