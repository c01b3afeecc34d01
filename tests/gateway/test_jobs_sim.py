"""Jobs against the real rehap-sim, over a pty and over TCP (issue 5, Done
when): a routine runs to completion with progress 0 -> 100 %, with either
controller; hold, resume, cancel and e-stop work where they make sense and
are refused with a reason where they do not; one job at a time; with 1 % of
the serial bytes corrupted both ways the routine still completes, nothing
lost, nothing corrupted executed."""

from __future__ import annotations

import asyncio
import os

import pytest
from conftest import LIMITS, LONG_ROUTINE, gateway, progress_of, run_async, start_job, start_running, transitions_of, until

from rehap_gateway.api import models as api
from rehap_gateway.protocol import DeviceState


@pytest.mark.parametrize("controller", ["paper", "rehap"])
def test_a_routine_runs_to_completion_with_progress_from_0_to_100_percent(sim, controller):
    async def main():
        async with gateway(sim.url) as service:
            reply = await service.command(start_job(controller=controller))
            assert reply.accepted, reply
            job = service.runner.job
            await service.runner.wait_final(job, 8)
            faults = [m.fault.name for m in service.seen if isinstance(m, api.FaultEvent)]
            assert job.state.value == "completed", (job.snapshot(), faults)
            progress = progress_of(service, job.job_id)
            assert progress[0] == 0.0 and progress[-1] == 1.0
            assert all(b >= a for a, b in zip(progress, progress[1:])), "progress never goes back"
            assert len(progress) >= 10, "progress published while running"
            assert transitions_of(service, job.job_id) == ["queued", "running", "completed"]
            report = service.control.report
            assert report.state == DeviceState.IDLE
            assert report.last_completed_segment_id == job.last_segment_id
            assert report.commands_rejected == 0
            assert abs(report.femur_reference_deg - 0.5) < 1e-4 and abs(report.tibia_reference_deg - 0.5) < 1e-4
            # device time: 1.4 s of routine; the wall clock agrees within the comm latency
            assert abs((job.ended_ms - job.started_ms) - job.total_ms) < 400

    run_async(main(), 20)


def test_commands_are_refused_with_a_reason_when_no_job_runs(sim):
    async def main():
        async with gateway(sim.url) as service:
            for command, refusal in ((api.Hold(), "no_job"), (api.Resume(), "no_job"), (api.Cancel(), "no_job"),
                                     (api.ClearFault(fault_code=1), "wrong_state"), (api.JogKeepalive(), "wrong_state")):
                reply = await service.command(command)
                assert reply.status == "refused" and reply.refusal == refusal and reply.reason, reply
            bad = await service.command(api.StartJob(routine="t0.1a50b50\n", limits=LIMITS))
            assert bad.refusal == "routine_error" and "too fast" in bad.reason and bad.detail["errors"]
            outside = await service.command(api.StartJob(routine="a70\n", limits=LIMITS))
            assert outside.refusal == "routine_error" and "outside the limits" in outside.reason
            # e-stop is never refused while connected; the fault is cleared by name
            assert (await service.command(api.Estop())).accepted
            assert service.control.report.state == DeviceState.FAULT
            refused = await service.command(start_job())
            assert refused.refusal == "wrong_state" and "fault" in refused.reason
            wrong = await service.command(api.ClearFault(fault_code=5))
            assert wrong.refusal == "wrong_state" and "emergency_stop" in wrong.reason
            assert (await service.command(api.ClearFault(fault_code=1))).accepted
            assert service.control.report.state == DeviceState.LOCKED
            # and then a job runs again, from LOCKED, through configure and unlock
            assert (await service.command(start_job())).accepted
            await service.runner.wait_final(service.runner.job, 8)
            assert service.runner.job.state.value == "completed"

    run_async(main(), 25)


def test_hold_resume_cancel_in_a_running_job_and_one_job_at_a_time(sim):
    async def main():
        async with gateway(sim.url) as service:
            job = await start_running(service, executed_ms=100)
            second = await service.command(start_job())
            assert second.refusal == "job_active" and job.job_id in second.reason
            jog = await service.command(api.Jog(femur_deg=1.0))
            assert jog.refusal == "job_active" and job.job_id in jog.reason
            resume = await service.command(api.Resume())
            assert resume.refusal == "wrong_state" and "not held" in resume.reason
            assert (await service.command(api.Hold())).accepted
            await until(lambda: job.state.value == "held", 1)
            assert service.control.report.state == DeviceState.HELD
            again = await service.command(api.Hold())
            assert again.refusal == "wrong_state" and "already held" in again.reason
            # held: device time stops, so progress stops
            await asyncio.sleep(0.8)
            frozen = job.executed_ms
            await asyncio.sleep(0.3)
            assert job.executed_ms == frozen
            assert (await service.command(api.Resume())).accepted
            await until(lambda: job.state.value == "running", 1)
            await until(lambda: job.executed_ms > frozen + 200, 2)
            assert (await service.command(api.Cancel())).accepted
            await service.runner.wait_final(job, 3)
            assert job.state.value == "cancelled"
            assert transitions_of(service, job.job_id) == ["queued", "running", "held", "running", "cancelled"]
            assert service.control.report.state == DeviceState.IDLE
            assert (await service.command(api.Cancel())).refusal == "no_job"

    run_async(main(), 25)


def test_cancel_a_held_job_and_a_queued_one(sim):
    async def main():
        async with gateway(sim.url) as service:
            job = await start_running(service, executed_ms=None)
            assert (await service.command(api.Hold())).accepted
            assert (await service.command(api.Cancel())).accepted
            await service.runner.wait_final(job, 3)
            assert job.state.value == "cancelled"
            # queued: cancelled before any segment is sent
            assert (await service.command(start_job(LONG_ROUTINE))).accepted
            queued = service.runner.job
            assert queued.state.value == "queued"
            hold = await service.command(api.Hold())
            assert hold.refusal == "wrong_state" and "not started" in hold.reason
            assert (await service.command(api.Cancel())).accepted
            await service.runner.wait_final(queued, 3)
            assert queued.state.value == "cancelled" and queued.sent == 0
            assert service.control.report.state == DeviceState.IDLE

    run_async(main(), 20)


def test_estop_in_a_running_job_fails_it_and_motors_are_off(sim):
    async def main():
        async with gateway(sim.url) as service:
            job = await start_running(service, executed_ms=200)
            assert (await service.command(api.Estop())).accepted
            await service.runner.wait_final(job, 1)
            assert job.state.value == "failed" and job.reason == "emergency stop"
            report = service.control.report
            assert report.state == DeviceState.FAULT and report.fault_code == 1
            assert report.femur_output_duty == 0.0 and report.tibia_output_duty == 0.0
            assert any(isinstance(m, api.FaultEvent) and m.fault.name == "emergency_stop" for m in service.seen)
            # a held job can be e-stopped too
            assert (await service.command(api.ClearFault(fault_code=1))).accepted
            job = await start_running(service, executed_ms=None)
            assert (await service.command(api.Hold())).accepted
            assert (await service.command(api.Estop())).accepted
            await service.runner.wait_final(job, 1)
            assert job.state.value == "failed"

    run_async(main(), 25)


def test_with_1_percent_of_bytes_corrupted_both_ways_the_routine_completes(make_sim, transport):
    sim = make_sim(transport, "--noise", "0.01", "--seed", os.environ.get("REHAP_NOISE_SEED", "7"))

    async def main():
        async with gateway(sim.url) as service:
            job = await start_running(service, "t0.6a1b1\nd0.2\nt0.6a0.5b0.5\nd0.2\nt0.6a1b1\nd0.2\nt0.6a0b0\n", timeout_s=5)
            # realtime commands get through the bad line too, exactly once
            assert (await service.command(api.Hold())).accepted
            await until(lambda: job.state.value == "held", 2)
            await asyncio.sleep(0.6)
            assert (await service.command(api.Resume())).accepted
            try:
                await service.runner.wait_final(job, 15)
            except TimeoutError:
                raise AssertionError(f"not final: {job.snapshot()} {service.control.report} "
                                     f"{service.connection.link.sender.counters} {service.connection.link.counters} "
                                     f"events={[type(m).__name__ for m in service.seen if isinstance(m, api.StateChangeEvent | api.ResistanceEvent | api.HoldReachedEvent | api.CommandRejectedEvent | api.ConnectionEvent)]} "
                                     f"stalls={service.connection.host_stalls} missed={service.control.events_missed}") from None
            assert job.state.value == "completed", job.snapshot()
            report = service.control.report
            assert report.last_completed_segment_id == job.last_segment_id
            # nothing corrupted was executed: the device refused nothing and
            # ended exactly where the routine does
            assert report.commands_rejected == 0
            assert abs(report.femur_reference_deg) < 1e-4 and abs(report.tibia_reference_deg) < 1e-4
            # and the line really was bad, both ways
            link = service.connection.link
            assert report.bad_frames > 0, "the device saw corrupted frames"
            assert link.decoder.counters.errors > 0, "the gateway saw corrupted frames"
            assert link.sender.counters.retransmissions > 0
            segments_done = [m.segment_id for m in service.seen if isinstance(m, api.SegmentCompletedEvent)]
            assert segments_done == sorted(segments_done), "segments completed in order"

    run_async(main(), 30)
