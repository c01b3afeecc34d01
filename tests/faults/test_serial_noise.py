"""Serial noise on the device link during a run.

Documented outcome (device/PROTOCOL.md, device/sim/README.md: frames are
CRC-checked, host → device frames acked, NAKed and retransmitted; a partial
frame is dropped after 20 ms of silence): motion continues, every segment
runs exactly once and the run ends ``completed``. Corrupted state reports
are dropped, so the stored reports thin out while the noise lasts, but
every report that arrives is stored, in both recordings, with no hole in
``seq``, and the gaps in device time stay short.
"""

from __future__ import annotations

from rig import Rig, assert_webapp_has_the_gateways_records, largest_gap, state_times_s

NOISE_PER_BYTE = 0.005  # 0.5 % of the bytes, both ways: a state report frame (~70 bytes) is hit ~30 % of the time


def test_a_run_through_serial_noise_completes_with_every_segment_once(rig: Rig) -> None:
    rig.stop_one("sim")
    rig.start_sim("--noise", str(NOISE_PER_BYTE))
    try:
        rig.ready(90)
        run = rig.start_run()
        done = rig.wait_run(run["id"], lambda r: r["state"] in ("completed", "failed", "interrupted", "cancelled"),
                            90, "the end")
        assert done["state"] == "completed", done["reason"]
        records = rig.gateway_records(run["job_id"])
        completed = [r["segment_id"] for r in records if r.get("kind") == "segment_completed"]
        assert len(completed) == len(set(completed)), f"a segment ran twice: {completed}"
        assert not [r for r in records if r.get("kind") in ("fault", "command_rejected")]
        report = assert_webapp_has_the_gateways_records(rig, run)
        assert report["executed_s"] >= report["planned_s"] - 0.1
        times = state_times_s(records)
        expected = (times[-1] - times[0]) * 100 + 1  # 100 Hz reports
        gap = largest_gap(times)
        assert gap < 0.5, f"no report for {gap:.3f} s of device time"
        print(f"serial noise {NOISE_PER_BYTE:.1%}/byte: run completed, {len(times)} of ~{expected:.0f} reports "
              f"arrived ({len(times) / expected:.0%}), largest gap {gap * 1000:.0f} ms of device time")
    finally:
        rig.stop_one("sim")
        rig.start_sim()
