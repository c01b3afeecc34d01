"""`rehap monitor` in another process: joins mid-run, backfills with no gap, prints people's lines."""

from __future__ import annotations

import json
import subprocess
import sys
import time

from rehap_gateway.api.models import FaultEvent, JobTransitionEvent, fault_info
from rehap_gateway.cli import format_event, format_state

from test_zenoh_helpers import DEVICE, Rig, endpoint, make_progress, make_state, rig, wait_subscribed  # noqa: F401


def _monitor(rig: Rig, *extra: str, duration_s: float = 3.0) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "rehap_gateway.cli", "monitor", *extra, "--connect", endpoint(rig.port),
         "--duration", str(duration_s)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )


def _run(rig: Rig, start: int, stop: int, period_s: float = 0.0) -> None:
    for i in range(start, stop):
        rig.emit(make_state(i, job_id="job-1"))
        if i % 20 == 0:
            rig.emit(make_progress(i, 300))
        if period_s:
            time.sleep(period_s)


def test_a_monitor_process_joining_mid_run_backfills_the_run_with_no_gap(rig: Rig) -> None:
    rig.emit(JobTransitionEvent(job_id="job-1", previous="queued", current="running"))
    _run(rig, 0, 150)
    monitor = _monitor(rig, DEVICE, "--json", duration_s=4.0)
    wait_subscribed(rig)  # the monitor is up and subscribed
    _run(rig, 150, 300, period_s=0.005)
    out, err = monitor.communicate(timeout=30)
    assert monitor.returncode == 0, err
    records = [json.loads(line) for line in out.splitlines()]
    assert not [r for r in records if "gap" in r]
    seqs = [r["seq"] for r in records]
    assert seqs == list(range(1, rig.recorder.last_seq + 1))
    assert records[0]["kind"] == "job_transition" and records[0]["live"] is False
    assert records[-1]["live"] is True


def test_the_monitor_finds_the_only_device_present_and_prints_readable_lines(rig: Rig) -> None:
    monitor = _monitor(rig, "--state-hz", "50", duration_s=3.0)
    wait_subscribed(rig)
    rig.emit(JobTransitionEvent(job_id="job-1", previous="queued", current="running"))
    _run(rig, 0, 50, period_s=0.01)
    rig.emit(FaultEvent(fault=fault_info(5), job_id="job-1"))
    out, err = monitor.communicate(timeout=30)
    assert monitor.returncode == 0, err
    assert f"monitoring {DEVICE}" in out
    assert "job job-1 queued -> running" in out
    assert "FAULT following_error" in out
    assert "femur" in out and "tibia" in out


def test_the_monitor_says_so_when_no_gateway_is_present(tmp_path) -> None:
    rig = Rig(tmp_path)
    try:
        rig.loop.run(rig.server.close())  # the router stays, the gateway's token goes
        monitor = _monitor(rig, duration_s=1.0)
        out, err = monitor.communicate(timeout=30)
        assert monitor.returncode == 2 and "no gateway is present" in err
    finally:
        rig.close()


def test_the_monitor_refuses_a_zenoh_config_that_scouts(tmp_path) -> None:
    config = tmp_path / "z.json5"
    config.write_text('{mode: "client", connect: {endpoints: ["tcp/127.0.0.1:1"]}}')
    result = subprocess.run([sys.executable, "-m", "rehap_gateway.cli", "monitor", "x", "--zenoh-config", str(config)],
                            capture_output=True, text=True, timeout=30)
    assert result.returncode == 2 and "multicast" in result.stderr


def test_state_and_event_lines_name_links_units_and_faults() -> None:
    state = make_state(12, job_id="j")
    state.seq = 7
    line = format_state(state, make_progress(50, 100))
    assert line.startswith("[7] running") and "femur   11.90 (ref   12.00) deg" in line and "50.0 %" in line
    assert format_event(FaultEvent(fault=fault_info(6))).startswith("FAULT stall")


def test_the_monitor_says_when_the_position_is_lost_and_set_again() -> None:
    import io

    from rehap_gateway.api.models import PositionSetEvent
    from rehap_gateway.cli import MonitorView

    out = io.StringIO()
    view = MonitorView(out, DEVICE, json_lines=False, state_hz=0)
    for i, valid in enumerate((True, False, False, True)):
        state = make_state(i, state="locked")
        state.seq, state.position_valid = i + 1, valid
        view.show(state, True)
    view.show(PositionSetEvent(seq=5, femur_deg=10.0, tibia_deg=20.0, femur_was_deg=11.5, tibia_was_deg=19.0), True)
    lines = out.getvalue().splitlines()
    assert lines == ["[2] POSITION UNKNOWN: no job can start until set_position confirms the leg's pose",
                     "[4] position valid again",
                     "[5] position set: femur 10.00 deg (was 11.50), tibia 20.00 deg (was 19.00)"]
    lost = make_state(1)
    lost.position_valid = False
    assert "POSITION UNKNOWN" in format_state(lost)
    assert "POSITION" not in format_state(make_state(1))
