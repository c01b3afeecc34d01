"""The Zenoh API's payload models and key expressions."""

from __future__ import annotations

import json

import pytest
from pydantic import ValidationError

from rehap_gateway.api import models as m
from rehap_gateway.api.keys import ALL_ALIVE, DeviceKeys, device_id_from_key
from rehap_gateway.protocol import DeviceState, StateReport
from rehap_routines.limits import DEFAULT_LIMITS


def _report(**over) -> StateReport:
    fields = dict(
        device_time_us=123_000, state=DeviceState.RUNNING, queue_credits=5, fault_code=0, config_crc=0xABCD,
        segment_id=3, segment_elapsed_ms=250, femur_reference_deg=10.0, femur_position_deg=9.5,
        femur_velocity_deg_s=2.0, femur_output_duty=0.3, tibia_reference_deg=20.0, tibia_position_deg=19.0,
        tibia_velocity_deg_s=-1.0, tibia_output_duty=-0.2, frames_accepted=1, bad_frames=0, naks_sent=0,
        overruns=0, tx_dropped=0, faults_raised=0, events_emitted=0, commands_rejected=0,
        last_completed_segment_id=2,
    )
    fields.update(over)
    return StateReport(**fields)


def test_a_state_report_becomes_a_state_with_both_links_named() -> None:
    state = m.State.from_report(_report(), device_id="rig-1", device_time_us=2**32 + 5, job_id="j1")
    assert state.state == "running" and state.fault is None
    assert state.femur.reference_deg == 10.0 and state.tibia.position_deg == 19.0
    assert state.device_time_us == 2**32 + 5  # the unwrapped time the caller passes
    assert (state.queue_credits, state.segment_id, state.last_completed_segment_id) == (5, 3, 2)
    assert m.parse_record(state.model_dump_json()) == state


def test_a_latched_fault_is_named_from_the_fault_table() -> None:
    state = m.State.from_report(_report(state=DeviceState.FAULT, fault_code=5), device_id="rig-1")
    assert state.state == "fault" and state.fault.name == "following_error"
    assert m.fault_info(999).name == "unknown"


@pytest.mark.parametrize(
    "payload, cls",
    [
        ({"command": "hold"}, m.Hold),
        ({"command": "resume"}, m.Resume),
        ({"command": "cancel"}, m.Cancel),
        ({"command": "estop"}, m.Estop),
        ({"command": "clear_fault", "fault_code": 5}, m.ClearFault),
        ({"command": "discomfort"}, m.Discomfort),
        ({"command": "jog", "femur_deg": 12.5}, m.Jog),
        ({"command": "jog_keepalive"}, m.JogKeepalive),
        ({"command": "start_job", "routine": "a10\nb20", "limits": json.loads(DEFAULT_LIMITS.model_dump_json())}, m.StartJob),
    ],
)
def test_every_command_parses_to_its_own_class(payload, cls) -> None:
    command = m.parse_command(json.dumps(payload))
    assert type(command) is cls
    assert m.parse_command(command.model_dump_json()) == command


@pytest.mark.parametrize(
    "payload",
    ['{"command": "launch"}', '{"command": "hold", "force": 1}', '{"command": "clear_fault", "fault_code": 0}',
     '{"command": "jog", "femur_deg": NaN}', '{"command": "start_job", "routine": "a1"}', "[]"],
)
def test_a_bad_command_is_refused_by_validation(payload) -> None:
    with pytest.raises(ValidationError):
        m.parse_command(payload)


def test_start_job_limits_are_checked_against_the_device_envelope() -> None:
    limits = json.loads(DEFAULT_LIMITS.model_dump_json())
    limits["tibia"]["max_speed_deg_s"] = 1000.0
    with pytest.raises(ValidationError, match="cap"):
        m.StartJob.model_validate({"routine": "a1", "limits": limits})


def test_replies_say_accepted_or_refused_with_a_code_and_a_reason() -> None:
    request = m.Hold(request_id="r9")
    ok = m.CommandReply.accept(request, job_id="j")
    no = m.CommandReply.refuse(request, "wrong_state", "nothing is running")
    assert ok.accepted and ok.request_id == "r9" and ok.command == "hold"
    assert not no.accepted and (no.refusal, no.reason) == ("wrong_state", "nothing is running")
    with pytest.raises(ValidationError):
        m.CommandReply(command="hold", status="maybe")


def test_every_event_kind_round_trips_through_the_record_union() -> None:
    events = [
        m.FaultEvent(fault=m.fault_info(1)),
        m.StateChangeEvent(previous="idle", current="running"),
        m.JobTransitionEvent(job_id="j", previous="running", current="held"),
        m.ResistanceEvent(femur=True, tibia=False, femur_deg=1.0, tibia_deg=2.0),
        m.HoldReachedEvent(femur_deg=1.0, tibia_deg=2.0),
        m.SegmentCompletedEvent(segment_id=4),
        m.CommandRejectedEvent(rejected_type=0x12, reason="wrong_state"),
        m.DiscomfortEvent(issued_by="patient"),
        m.ConnectionEvent(status="device_reset", boot_id=7),
        m.CommandEvent(command="hold", status="accepted"),
    ]
    kinds = {e.kind for e in events}
    assert len(kinds) == len(events)
    for event in events:
        assert m.parse_event(event.model_dump_json()) == event
        assert m.parse_record(event.model_dump_json()) == event


def test_job_progress_is_bounded_to_0_1() -> None:
    with pytest.raises(ValidationError):
        m.JobProgress(job_id="j", state="running", progress=1.2, elapsed_s=1, remaining_s=0, total_s=1)
    with pytest.raises(ValidationError):
        m.JobProgress(job_id="j", state="paused", progress=0.5, elapsed_s=1, remaining_s=0, total_s=1)


def test_history_query_limits_are_bounded_and_unknown_fields_refused() -> None:
    assert m.HistoryQuery().after_seq == 0
    for bad in ({"limit": 0}, {"limit": m.MAX_HISTORY_LIMIT + 1}, {"after_seq": -1}, {"since": 3}):
        with pytest.raises(ValidationError):
            m.HistoryQuery.model_validate(bad)


def test_a_newer_gateway_adding_a_field_does_not_break_an_older_client() -> None:
    data = json.loads(m.State.from_report(_report(), device_id="d").model_dump_json())
    data["torque_nm"] = 3.0
    assert m.parse_record(data).state == "running"


def test_keys_are_defined_once_under_rehap_device_id() -> None:
    keys = DeviceKeys("rig-1")
    assert (keys.state, keys.event, keys.job, keys.cmd, keys.history, keys.alive) == (
        "rehap/rig-1/state", "rehap/rig-1/event", "rehap/rig-1/job", "rehap/rig-1/cmd",
        "rehap/rig-1/history", "rehap/rig-1/alive")
    assert ALL_ALIVE == "rehap/*/alive" and device_id_from_key(keys.alive) == "rig-1"
    assert device_id_from_key("other/x") is None


@pytest.mark.parametrize("bad", ["", "a/b", "*", "rig 1", "$x", "a" * 65, "-rig"])
def test_a_device_id_that_is_not_one_key_chunk_is_refused(bad) -> None:
    with pytest.raises(ValueError, match="device id"):
        DeviceKeys(bad)


def test_state_from_report_is_exactly_what_validation_would_build() -> None:
    """from_report (built for speed: it runs at 100 Hz) must build what
    the field-by-field constructor would, for every device state and a fault."""
    for state in DeviceState:
        for fault_code, valid in ((0, 1), (7, 0)):
            report = StateReport(
                device_time_us=123, state=state, queue_credits=6, fault_code=fault_code, config_crc=0xABCDEF01,
                segment_id=4, segment_elapsed_ms=250, femur_reference_deg=12.5, femur_position_deg=12.25,
                femur_velocity_deg_s=-1.5, femur_output_duty=0.25, tibia_reference_deg=40.0, tibia_position_deg=39.5,
                tibia_velocity_deg_s=2.0, tibia_output_duty=-0.125, frames_accepted=1, bad_frames=0, naks_sent=0,
                overruns=0, tx_dropped=0, faults_raised=0, events_emitted=0, commands_rejected=0,
                last_completed_segment_id=3, position_valid=valid,
            )
            built = m.State.from_report(report, device_id="rig-1", job_id="job-1", received_unix_ns=5)
            validated = m.State.model_validate_json(built.model_dump_json())
            assert validated == m.State.model_validate(built.model_dump())
            assert validated.model_dump() == built.model_dump()
            assert list(validated.model_dump()) == list(built.model_dump()), "same fields, same order"
            assert built.state == state.name.lower() and built.position_valid is bool(valid)
            assert (built.fault is None) == (fault_code == 0) and built.femur.position_deg == 12.25
