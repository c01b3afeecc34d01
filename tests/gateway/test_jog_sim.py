"""Capture-mode jog against the real rehap-sim: live setpoints move the leg
at no more than the patient's speed, and the dead-man holds it when the
keep-alives stop (500 ms)."""

from __future__ import annotations

import asyncio
import time

from conftest import gateway, run_async, start_job, until

from rehap_gateway.api import models as api
from rehap_gateway.jobs import PatientSettings
from rehap_gateway.protocol import Controller, DeviceState
from rehap_routines import Limits, LinkLimits

SLOW = Limits(femur=LinkLimits(min_deg=-5, max_deg=60, max_speed_deg_s=5),
              tibia=LinkLimits(min_deg=-10, max_deg=90, max_speed_deg_s=5))


def test_jog_moves_towards_the_target_rate_limited_and_the_dead_man_holds(sim):
    async def main():
        async with gateway(sim.url) as service:
            # the paper's controller: the one the simulated plant follows well today
            service.jog_patient = PatientSettings(controller=Controller.PAPER, resistance_sensitivity=0.0)
            reply = await service.command(api.Jog(femur_deg=1.0, tibia_deg=1.0, limits=SLOW))
            assert reply.accepted, reply
            assert service.jogger.state == "jogging"
            second = await service.command(start_job())
            assert second.refusal == "job_active" and "jog" in second.reason
            outside = await service.command(api.Jog(femur_deg=80.0))
            assert outside.refusal == "out_of_limits"
            started = time.monotonic()
            peak = 0.0
            while time.monotonic() - started < 1.2:
                ka = await service.command(api.JogKeepalive())
                assert ka.accepted, (service.jogger.reason, service.control.report)
                report = await service.control.next_report(1)
                peak = max(peak, abs(report.femur_velocity_deg_s), abs(report.tibia_velocity_deg_s))
                await asyncio.sleep(0.05)
            report = service.control.report
            assert report.femur_reference_deg > 0.3, "the leg moved towards the target"
            assert peak <= 5 * 1.2, f"never above the patient's speed (+ the overspeed margin): {peak:.2f}"
            # let go: the dead-man trips and nothing moves any more
            let_go = time.monotonic()
            await until(lambda: service.jogger.state == "off", 1.0)
            tripped_ms = (time.monotonic() - let_go) * 1000
            assert "dead-man" in service.jogger.reason
            assert 380 <= tripped_ms <= 700  # 500 ms from the last keep-alive, sent up to ~70 ms before let_go
            await until(lambda: service.control.report.state == DeviceState.IDLE, 2)
            rest = service.control.report.femur_reference_deg
            await asyncio.sleep(0.4)
            assert service.control.report.femur_reference_deg == rest
            assert (await service.command(api.JogKeepalive())).refusal == "wrong_state"
            # and the device is free for a job again
            assert (await service.command(start_job("t0.6a0.5b0.5\n"))).accepted
            await service.runner.wait_final(service.runner.job, 5)
            assert service.runner.job.state.value == "completed"

    run_async(main(), 20)
