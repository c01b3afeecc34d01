"""The gateway SIGKILLed mid-run, then restarted.

Documented outcome (device/FAULTS.md host_silence, gateway/README.md):
the device hears no host frame, holds at 300 ms (RUNNING → HELD) and at
1 s latches ``host_silence`` with the motors off; the worm gears keep the
leg where it is. The restarted gateway finds the fault latched and never
restarts motion; the webapp marks the run ``interrupted``. What the killed
gateway stored (all but its last ≤ 500 ms batch) is in the webapp too.
"""

from __future__ import annotations

import time

import pytest

from rig import Rig, assert_webapp_has_the_gateways_records, largest_gap, state_times_s, wait_for

SEEN: dict[str, int] = {}  # what the kill test saw, for the sequence-number check below


def test_the_device_holds_then_faults_and_the_run_ends_interrupted(rig: Rig) -> None:
    run = rig.run_under_way(0.2)
    killed_at = rig.kill("gateway")
    assert wait_for(lambda: not rig.device().get("present"), 30), "the webapp still sees the killed gateway"
    before = rig.gateway_records(run["job_id"])
    last_state = [r for r in before if r["topic"] == "state"][-1]
    time.sleep(max(0.0, killed_at + 1.5 - time.monotonic()))  # past host_fault_ms: the fault path, not the hold
    rig.start_gateway(rig.gateway_env)
    after = wait_for(lambda: [r for r in rig.gateway_records_after(before[-1]["seq"]) if r["topic"] == "state"], 60)
    first = after[0]
    # motion stopped: the device latched host silence, the motors are off, the leg is where it was
    assert first["state"] == "fault" and first["fault"]["name"] == "host_silence", first
    assert first["femur"]["output_duty"] == 0.0 and first["tibia"]["output_duty"] == 0.0
    moved = max(abs(first[link]["position_deg"] - last_state[link]["position_deg"]) for link in ("femur", "tibia"))
    assert moved < 1.0, f"the leg moved {moved:.2f} deg after the gateway died"
    # the routine did not go on: no segment completed beyond the one executing when the gateway died
    assert first["last_completed_segment_id"] <= max(last_state["segment_id"], last_state["last_completed_segment_id"])
    # nothing restarts by itself: the run ends interrupted, the device stays in its fault
    done = rig.wait_run(run["id"], lambda r: r["state"] in ("completed", "failed", "interrupted", "cancelled"), 90,
                        "the end")
    assert done["state"] == "interrupted", done
    # the webapp's view of the device follows its live states (batched, ~0.1 s behind)
    assert wait_for(lambda: rig.device()["state"] == "fault", 10), rig.device()
    since = rig.gateway_records_after(before[-1]["seq"], 10_000)
    assert not any(r["job_id"] for r in since)  # no job on the new gateway
    assert {r["state"] for r in since if r["topic"] == "state"} == {"fault"}  # never moving again by itself
    # what the dead gateway stored is all in the webapp, and it has no hole up to the kill
    stored = assert_webapp_has_the_gateways_records(rig, run, gateway_crashed=True)["records"]
    SEEN["webapp_last_seq"], SEEN["restart_first_seq"] = stored["last_seq"], since[0]["seq"]
    gap = largest_gap(state_times_s(before))
    assert gap < 0.5, f"the stored reports before the kill have a {gap:.3f} s hole"
    silent_s = (first["device_time_us"] - last_state["device_time_us"]) / 1e6
    print(f"gateway kill: leg moved {moved:.3f} deg; device time from the last stored report to the restarted "
          f"gateway's first {silent_s:.2f} s; run {done['state']} ({done['reason']})")


def test_a_restarted_gateway_never_reuses_a_sequence_number_it_published() -> None:
    if not SEEN:
        pytest.skip("needs test_the_device_holds_then_faults_and_the_run_ends_interrupted")
    assert SEEN["restart_first_seq"] > SEEN["webapp_last_seq"], SEEN
