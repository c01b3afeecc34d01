"""set_position against the real rehap-sim, over a pty and over TCP: the
device's joint angles are re-referenced only while it is LOCKED with no job,
inside the envelope; the state says whether the position is valid, and the
device's position_set event is published with the angles before and after.

The loss of the position itself: rehap-sim --faults makes the femur's
encoder count jump in the running simulator; the device faults, clear_fault brings it
back LOCKED with the position unknown, a job is refused with
position_unknown until set_position, then a job runs."""

from __future__ import annotations

import json

from conftest import ROUTINE, gateway, run_async, start_job, start_running, states_in, until

from rehap_gateway.api import models as api
from rehap_gateway.protocol import DeviceState


def _position_set_events(service):
    return [m for m in service.seen if isinstance(m, api.PositionSetEvent)]


def test_set_position_re_references_a_locked_device_and_is_refused_where_it_does_not_apply(sim):
    async def main():
        async with gateway(sim.url) as service:
            report = await service.control.next_report(1)
            assert report.state == DeviceState.LOCKED and report.position_valid == 1  # a power-on boot
            states = states_in(service.seen)
            assert states and all(s.position_valid is True for s in states)
            connected = [m for m in service.seen if isinstance(m, api.ConnectionEvent) and m.status == "connected"]
            assert connected and connected[-1].position_valid is True

            # outside the device envelope (femur -5..115, tibia -10..135): refused here, nothing sent
            for femur, tibia, link in ((116.0, 0.0, "femur"), (0.0, -10.5, "tibia")):
                reply = await service.command(api.SetPosition(femur_deg=femur, tibia_deg=tibia))
                assert reply.refusal == "out_of_limits" and link in reply.reason and "envelope" in reply.reason, reply
            assert _position_set_events(service) == []

            # LOCKED: the device takes the links to be where the therapist says
            f0, t0 = report.femur_position_deg, report.tibia_position_deg
            reply = await service.command(api.SetPosition(femur_deg=f0 + 2.0, tibia_deg=t0 + 1.0, issued_by="therapist"))
            assert reply.accepted, reply
            assert abs(reply.detail["femur_deg"] - (f0 + 2.0)) < 0.05 and abs(reply.detail["tibia_deg"] - (t0 + 1.0)) < 0.05
            assert reply.detail["position_valid"] is True
            assert abs(reply.detail["femur_was_deg"] - f0) < 0.05 and abs(reply.detail["tibia_was_deg"] - t0) < 0.05
            (event,) = _position_set_events(service)
            assert abs(event.femur_deg - (f0 + 2.0)) < 1e-3 and abs(event.tibia_deg - (t0 + 1.0)) < 1e-3
            assert abs(event.femur_was_deg - f0) < 0.05 and event.event_index and "position set" in event.message
            after = await service.control.next_report(1)
            assert after.state == DeviceState.LOCKED, "re-referencing never releases the motors"
            assert abs(after.femur_position_deg - (f0 + 2.0)) < 0.05

            # while a job runs: refused, and the job goes on to completion
            job = await start_running(service, ROUTINE, executed_ms=None)
            refused = await service.command(api.SetPosition(femur_deg=1.0, tibia_deg=1.0))
            assert refused.refusal == "job_active" and job.job_id in refused.reason, refused
            await service.runner.wait_final(job, 8)
            assert job.state.value == "completed", job.snapshot()

            # IDLE (unlocked, holding the leg): not the state for it
            idle = await service.command(api.SetPosition(femur_deg=1.0, tibia_deg=1.0))
            assert idle.refusal == "wrong_state" and "LOCKED" in idle.reason, idle
            # a latched fault: clear it first
            assert (await service.command(api.Estop())).accepted
            faulted = await service.command(api.SetPosition(femur_deg=1.0, tibia_deg=1.0))
            assert faulted.refusal == "wrong_state" and "clear it first" in faulted.reason, faulted
            assert len(_position_set_events(service)) == 1, "nothing refused reached the device"
            # cleared: LOCKED again, and it applies again
            assert (await service.command(api.ClearFault(fault_code=1))).accepted
            again = await service.command(api.SetPosition(femur_deg=0.5, tibia_deg=0.5))
            assert again.accepted, again
            assert len(_position_set_events(service)) == 2
            assert service.control.report.commands_rejected == 0, "the gateway never sent what the device refuses"

    run_async(main(), 30)


def test_a_position_lost_to_an_encoder_fault_refuses_jobs_until_set_position(make_sim, transport, tmp_path):
    faults = tmp_path / "faults.json"
    # The femur's count jumps by 200 edges 1 s after power-up, without the
    # decoder's quadrature flag (that one is sticky until a reset, so the
    # fault could not be cleared): encoder_jump, and the position is lost.
    faults.write_text(json.dumps([{"type": "encoder_jump", "link": "a", "at_s": 1.0, "counts": -200, "flag": False}]))
    sim = make_sim(transport, "--faults", str(faults))

    async def main():
        async with gateway(sim.url) as service:
            await until(lambda: service.control.report is not None and service.control.report.fault_code != 0, 5, "the encoder fault")
            fault = service.control.report.fault_code
            cleared = await service.command(api.ClearFault(fault_code=fault))
            assert cleared.accepted, cleared
            await until(lambda: service.control.report.state == DeviceState.LOCKED, 2, "LOCKED after clear_fault")
            assert service.control.report.position_valid == 0, "clear_fault never restores a lost position"
            assert states_in(service.seen)[-1].position_valid is False

            refused = await service.command(start_job(ROUTINE))
            assert refused.refusal == "position_unknown" and "set_position" in refused.reason, refused

            # the therapist puts the leg at a known pose and confirms it
            reply = await service.command(api.SetPosition(femur_deg=0.0, tibia_deg=0.0, issued_by="therapist"))
            assert reply.accepted and reply.detail["position_valid"] is True, reply
            job = await start_running(service, ROUTINE, executed_ms=None)
            await service.runner.wait_final(job, 10)
            assert job.state.value == "completed", job.snapshot()

    run_async(main(), 40)
