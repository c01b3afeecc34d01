"""LiveState, the state message the gateway publishes without building the
pydantic model: its JSON is byte for byte State.model_dump_json(), and it
validates as a State, for any report."""

from __future__ import annotations

import math
import struct

from hypothesis import given, settings
from hypothesis import strategies as st

from rehap_gateway.api.live_state import LiveState
from rehap_gateway.api.models import State, parse_record
from rehap_gateway.protocol import DeviceState, StateReport
from rehap_gateway.protocol.faults import FAULTS
from rehap_gateway.recording import Recorder

U8, U16, U32 = (st.integers(0, 2**n - 1) for n in (8, 16, 32))


def _f32(value: float) -> float:
    """What the protocol's F32 decode gives: a float32 widened to a double."""
    return struct.unpack("<f", struct.pack("<f", value))[0]


#: any double the device could send, as decoded (float32 values, subnormals,
#: ±0, huge and tiny exponents), plus plain doubles for good measure
F32 = st.floats(width=32, allow_nan=True, allow_infinity=True).map(_f32)
FINITE_F32 = st.floats(width=32, allow_nan=False, allow_infinity=False).map(_f32)
DOUBLES = st.floats(allow_nan=False, allow_infinity=False)
FAULT_CODES = st.sampled_from([0, *sorted(int(code) for code in FAULTS), 0xFFFF])
TEXT = st.text(max_size=24)  # device and job ids: any text, quotes, controls and non-ASCII included


def reports(floats: st.SearchStrategy[float]) -> st.SearchStrategy[StateReport]:
    return st.builds(
        StateReport,
        device_time_us=U32, state=st.sampled_from(list(DeviceState)), queue_credits=U8, fault_code=FAULT_CODES,
        config_crc=U32, segment_id=U32, segment_elapsed_ms=U32,
        femur_reference_deg=floats, femur_position_deg=floats, femur_velocity_deg_s=floats, femur_output_duty=floats,
        tibia_reference_deg=floats, tibia_position_deg=floats, tibia_velocity_deg_s=floats, tibia_output_duty=floats,
        frames_accepted=U32, bad_frames=U32, naks_sent=U32, overruns=U32, tx_dropped=U32, faults_raised=U32,
        events_emitted=U32, commands_rejected=U32, last_completed_segment_id=U32, position_valid=st.sampled_from([0, 1]),
    )


def live_states(floats: st.SearchStrategy[float]) -> st.SearchStrategy[LiveState]:
    return st.builds(
        LiveState, reports(floats), device_id=TEXT, device_time_us=st.integers(0, 2**53),
        job_id=st.none() | TEXT, received_unix_ns=st.integers(0, 2**63 - 1),
        gateway_time_s=st.one_of(DOUBLES.filter(lambda t: t >= 0), st.just(1797517317.3847396)),
    )


@settings(max_examples=300, deadline=None)
@given(live_states(F32 | DOUBLES), st.integers(0, 2**62))
def test_its_json_is_exactly_the_models(live: LiveState, seq: int) -> None:
    live.seq = seq
    model = State.model_validate(live.as_dict())
    assert live.to_json_bytes() == model.model_dump_json().encode()
    assert live.model() == model


@settings(max_examples=200, deadline=None)
@given(live_states(FINITE_F32))
def test_its_json_validates_as_a_state_with_the_same_fields(live: LiveState) -> None:
    parsed = State.model_validate_json(live.to_json_bytes())
    r = live.report
    assert parsed.femur.position_deg == r.femur_position_deg and parsed.tibia.output_duty == r.tibia_output_duty
    assert (parsed.device_id, parsed.job_id, parsed.device_time_us) == (live.device_id, live.job_id, live.device_time_us)
    assert parsed.state == DeviceState(r.state).name.lower()
    assert (parsed.fault is None) == (r.fault_code == 0)
    assert parsed.position_valid is bool(r.position_valid)


def test_a_non_finite_reading_is_null_as_the_model_writes_it() -> None:
    report = StateReport(
        device_time_us=1, state=DeviceState.FAULT, queue_credits=0, fault_code=5, config_crc=0, segment_id=0,
        segment_elapsed_ms=0, femur_reference_deg=math.nan, femur_position_deg=math.inf, femur_velocity_deg_s=-math.inf,
        femur_output_duty=0.0, tibia_reference_deg=1e-7, tibia_position_deg=1.5e-5, tibia_velocity_deg_s=1e16,
        tibia_output_duty=-0.0, frames_accepted=0, bad_frames=0, naks_sent=0, overruns=0, tx_dropped=0,
        faults_raised=1, events_emitted=0, commands_rejected=0, last_completed_segment_id=0,
    )
    live = LiveState(report, device_id="rig-1")
    text = live.to_json_bytes().decode()
    assert '"reference_deg":null,"position_deg":null,"velocity_deg_s":null' in text
    assert text == State.model_validate(live.as_dict()).model_dump_json()
    assert '"fault":{"code":5,"name":"following_error"' in text


def test_the_recorder_stamps_and_stores_it_like_a_model(tmp_path) -> None:
    report = StateReport(
        device_time_us=7, state=DeviceState.IDLE, queue_credits=8, fault_code=0, config_crc=1, segment_id=0,
        segment_elapsed_ms=0, femur_reference_deg=1.0, femur_position_deg=1.0, femur_velocity_deg_s=0.0,
        femur_output_duty=0.0, tibia_reference_deg=2.0, tibia_position_deg=2.0, tibia_velocity_deg_s=0.0,
        tibia_output_duty=0.0, frames_accepted=0, bad_frames=0, naks_sent=0, overruns=0, tx_dropped=0,
        faults_raised=0, events_emitted=0, commands_rejected=0, last_completed_segment_id=0, position_valid=1,
    )
    with Recorder(tmp_path / "r.db", device_id="rig-1") as recorder:
        stamped, payload = recorder.record(LiveState(report, job_id="job-1"))
        again, _ = recorder.record(LiveState(report))
        assert (stamped.seq, again.seq, stamped.device_id) == (1, 2, "rig-1")
        record = parse_record(recorder.read(0).payloads[0])
        assert isinstance(record, State) and record.seq == 1 and record.device_id == "rig-1"
        assert record.model_dump_json().encode() == payload
        assert [run.job_id for run in recorder.runs()] == ["job-1"]
