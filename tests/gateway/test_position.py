"""The gateway's side of a lost position, against a scripted device (the
same flow against the real simulator is in test_position_sim.py; the
scripted one also reaches the race the simulator cannot time: the position
lost between the gateway's check and the unlock). The device reports ``position_valid = 0``
(after an encoder fault and clear_fault): a job or a jog is refused with
``position_unknown`` before anything is sent; set_position is sent with the
therapist's angles and accepted once a report shows the position valid;
then a job starts. A device that refuses unlock with position_unknown (the
position lost between the check and the unlock) fails the job with a reason
that says what to do."""

from __future__ import annotations

import asyncio

import pytest
from conftest import free_port, run_async, start_job, states_in, until
from pydantic import ValidationError

from rehap_gateway.api import models as api
from rehap_gateway.connection import ConnectionState, DeviceIdentity
from rehap_gateway.protocol import (
    PROTOCOL_HASH,
    CommandRejected,
    Configure,
    DeviceState,
    PositionSet,
    RejectReason,
    SetPosition,
    StateReport,
    Unlock,
)
from rehap_gateway.service import GatewayService


def report(state: DeviceState = DeviceState.LOCKED, *, position_valid: int = 0, config_crc: int = 0,
           rejected: int = 0, femur: float = 12.0, tibia: float = 30.0, t_us: int = 0) -> StateReport:
    return StateReport(
        device_time_us=t_us, state=state, queue_credits=15, fault_code=0, config_crc=config_crc, segment_id=0,
        segment_elapsed_ms=0, femur_reference_deg=femur, femur_position_deg=femur, femur_velocity_deg_s=0.0,
        femur_output_duty=0.0, tibia_reference_deg=tibia, tibia_position_deg=tibia, tibia_velocity_deg_s=0.0,
        tibia_output_duty=0.0, frames_accepted=0, bad_frames=0, naks_sent=0, overruns=0, tx_dropped=0,
        faults_raised=1, events_emitted=1, commands_rejected=rejected, last_completed_segment_id=0,
        position_valid=position_valid,
    )


class ScriptedDevice:
    """A few lines of the device's command handling under a real
    GatewayService, in place of the link: it records what the gateway
    submits, acknowledges it, acts on it before its next report (configure,
    set_position; unlock refused while the position is unknown) and
    reports every 10 ms while :meth:`reporting`."""

    def __init__(self, service: GatewayService, *, position_valid: bool) -> None:
        self.service = service
        self.sent: list = []
        self.t_us = 0
        self.state = DeviceState.LOCKED
        self.position_valid = position_valid
        self.angles = (12.0, 30.0)
        self.config_crc = 0
        self.rejected = 0
        self.events = 1
        self.set_position_refusal: tuple[RejectReason, int] | None = None
        connection = service.connection
        connection.state = ConnectionState.CONNECTED
        connection.submit = self._submit  # type: ignore[method-assign]
        connection.acknowledged = lambda ticket: ticket <= len(self.sent)  # type: ignore[method-assign]
        identity = DeviceIdentity(boot_id=7, firmware_version="scripted", protocol_hash=PROTOCOL_HASH,
                                  queue_capacity=16, window_frames=8, position_valid=position_valid)
        service.control.on_connected(identity, None)
        self.report()

    def _submit(self, message) -> int:
        self.sent.append(message)
        if isinstance(message, Configure):
            self.config_crc = message.config_crc
        elif isinstance(message, Unlock):
            if not self.position_valid:
                self._reject(message, RejectReason.POSITION_UNKNOWN, 0)
            else:
                self.state = DeviceState.IDLE
        elif isinstance(message, SetPosition):
            if self.set_position_refusal is not None:
                self._reject(message, *self.set_position_refusal)
            else:
                was, self.angles = self.angles, (message.femur_deg, message.tibia_deg)
                self.position_valid = True
                self._event(PositionSet, femur_deg=message.femur_deg, tibia_deg=message.tibia_deg,
                            femur_was_deg=was[0], tibia_was_deg=was[1])
        return len(self.sent)

    def _event(self, kind, **fields) -> None:
        self.events += 1
        self.say(kind(event_index=self.events, device_time_us=self.t_us, **fields))

    def _reject(self, message, reason: RejectReason, detail: int) -> None:
        self.rejected += 1
        self._event(CommandRejected, rejected_type=message.TYPE, reason=reason, detail=detail)

    def say(self, message) -> None:
        self.service.control.on_message(message, 0)

    def report(self) -> None:
        self.t_us += 10_000
        self.say(report(self.state, t_us=self.t_us, position_valid=int(self.position_valid), config_crc=self.config_crc,
                        rejected=self.rejected, femur=self.angles[0], tibia=self.angles[1]))

    async def reporting(self) -> None:
        while True:
            await asyncio.sleep(0.01)
            self.report()


def scripted(position_valid: bool) -> tuple[GatewayService, ScriptedDevice, list]:
    service = GatewayService(f"socket://127.0.0.1:{free_port()}", device_id="scripted")
    seen: list = []
    service.subscribe(seen.append)
    return service, ScriptedDevice(service, position_valid=position_valid), seen


def test_a_lost_position_refuses_jobs_until_set_position_and_then_a_job_starts():
    async def main():
        service, device, seen = scripted(position_valid=False)  # LOCKED after clear_fault, the position lost
        reporter = asyncio.get_running_loop().create_task(device.reporting())
        try:
            assert states_in(seen)[-1].position_valid is False
            refused = await service.command(start_job())
            assert refused.refusal == "position_unknown" and "set_position" in refused.reason, refused
            jog = await service.command(api.Jog(femur_deg=13.0))
            assert jog.refusal == "position_unknown" and "set_position" in jog.reason, jog
            assert device.sent == [], "nothing was sent to the device"

            # the therapist confirms the pose
            reply = await service.command(api.SetPosition(femur_deg=20.0, tibia_deg=35.0))
            assert reply.accepted, reply
            assert device.sent == [SetPosition(femur_deg=20.0, tibia_deg=35.0)]
            assert reply.detail == {"femur_deg": 20.0, "tibia_deg": 35.0, "position_valid": True,
                                    "femur_was_deg": 12.0, "tibia_was_deg": 30.0}
            (event,) = [m for m in seen if isinstance(m, api.PositionSetEvent)]
            assert (event.femur_deg, event.tibia_deg, event.femur_was_deg, event.tibia_was_deg) == (20.0, 35.0, 12.0, 30.0)
            assert states_in(seen)[-1].position_valid is True

            # now a job is accepted, compiled from the confirmed angles, and the device configured and unlocked
            started = await service.command(start_job("t1a21b36\n"))
            assert started.accepted, started
            await until(lambda: any(isinstance(m, Unlock) for m in device.sent), 1)
            assert service.runner.job.compiled.start.femur_deg == 20.0
        finally:
            reporter.cancel()

    run_async(main(), 10)


def test_an_unlock_refused_for_an_unknown_position_fails_the_job_saying_what_to_do():
    async def main():
        service, device, _ = scripted(position_valid=True)
        reporter = asyncio.get_running_loop().create_task(device.reporting())
        try:
            reply = await service.command(start_job("t1a13b31\n"))
            assert reply.accepted, reply
            device.position_valid = False  # lost between the gateway's check and the unlock
            job = service.runner.job
            await service.runner.wait_final(job, 3)
            assert job.state.value == "failed"
            assert "position_unknown" in job.reason and "set_position" in job.reason, job.reason
            assert [type(m) for m in device.sent] == [Configure, Unlock]
        finally:
            reporter.cancel()

    run_async(main(), 10)


@pytest.mark.parametrize("patient, expected", [
    ({"patient_height_m": 1.8, "patient_weight_kg": 80.0}, (1.8, 80.0)),
    ({}, (0.0, 0.0)),  # the gateway's capture-mode settings: no leg model
])
def test_a_jog_configures_the_device_with_the_patient_it_names(patient, expected):
    async def main():
        service, device, _ = scripted(position_valid=True)
        reporter = asyncio.get_running_loop().create_task(device.reporting())
        try:
            reply = await service.command(api.Jog(femur_deg=13.0, **patient))
            assert reply.accepted, reply
            await until(lambda: any(isinstance(m, Configure) for m in device.sent), 2)
            (configure,) = [m for m in device.sent if isinstance(m, Configure)]
            assert (configure.patient_height_m, configure.patient_weight_kg) == pytest.approx(expected)
        finally:
            reporter.cancel()

    run_async(main(), 10)


def test_set_position_is_refused_where_it_cannot_apply_and_the_devices_refusal_is_passed_on():
    async def main():
        service, device, _ = scripted(position_valid=False)
        for state, words in ((DeviceState.IDLE, "LOCKED"), (DeviceState.FAULT, "clear it first"), (DeviceState.HELD, "LOCKED")):
            device.state = state
            device.report()
            reply = await service.command(api.SetPosition(femur_deg=1.0, tibia_deg=1.0))
            assert reply.refusal == "wrong_state" and words in reply.reason, (state, reply)
        device.state = DeviceState.LOCKED
        device.report()
        for femur, tibia in ((-5.5, 0.0), (0.0, 136.0)):
            reply = await service.command(api.SetPosition(femur_deg=femur, tibia_deg=tibia))
            assert reply.refusal == "out_of_limits" and "envelope" in reply.reason, reply
        assert device.sent == []
        # the device's own refusal (an encoder still flagging errors) is passed on with its reason
        device.set_position_refusal = (RejectReason.WRONG_STATE, 3)
        reporter = asyncio.get_running_loop().create_task(device.reporting())
        try:
            reply = await service.command(api.SetPosition(femur_deg=1.0, tibia_deg=1.0))
        finally:
            reporter.cancel()
        assert reply.refusal == "device_rejected" and "set_position: wrong_state (the cause persists)" in reply.reason, reply
        assert not device.position_valid

    run_async(main(), 10)


def test_the_model_refuses_a_set_position_without_both_angles_or_with_no_number():
    for payload in ('{"command": "set_position", "femur_deg": 1.0}',
                    '{"command": "set_position", "femur_deg": 1.0, "tibia_deg": NaN}',
                    '{"command": "set_position", "femur_deg": 1.0, "tibia_deg": 2.0, "speed": 3}'):
        with pytest.raises(ValidationError):
            api.parse_command(payload)
    assert api.parse_command('{"command": "set_position", "femur_deg": 1, "tibia_deg": 2}') == \
        api.SetPosition(femur_deg=1.0, tibia_deg=2.0)
