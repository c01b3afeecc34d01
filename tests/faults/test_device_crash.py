"""The device (rehap-sim) crashes mid-run and comes back.

Documented outcome (gateway/README.md, jobs/runner.py; device/FAULTS.md
point 4): the gateway loses the link, ends the job ``interrupted`` (link
lost) and publishes that; it reconnects to the device that comes back
(a new boot: LOCKED, nothing queued) and never restarts motion. The
webapp's run ends ``interrupted`` with every record up to the crash.
"""

from __future__ import annotations

import time

from rig import Rig, assert_webapp_has_the_gateways_records, largest_gap, state_times_s, wait_for


def test_the_job_is_interrupted_and_the_returning_device_stays_still(rig: Rig) -> None:
    run = rig.run_under_way(0.2)
    crashed_at = rig.kill("sim")
    done = rig.wait_run(run["id"], lambda r: r["state"] in ("completed", "failed", "interrupted", "cancelled"), 30,
                        "the end")
    noticed_s = time.monotonic() - crashed_at
    assert done["state"] == "interrupted" and "link lost" in done["reason"], done
    rig.start_sim()
    # the job's end is the gateway's record (an event: committed at once), not the webapp's guess
    assert wait_for(lambda: rig.gateway_job_state(run["job_id"]) == "interrupted", 10), "the gateway did not record it"
    records = rig.gateway_records(run["job_id"])
    back = wait_for(lambda: [r for r in rig.gateway_records_after(records[-1]["seq"], 10_000)
                             if r.get("kind") == "connection" and r["status"] == "connected"], 60)
    assert back, "the gateway never reconnected to the returning device"
    time.sleep(1.0)  # a second of the returned device's reports
    since = [r for r in rig.gateway_records_after(back[0]["seq"], 10_000) if r["topic"] == "state"]
    assert since and not any(r["job_id"] for r in since)
    assert {r["state"] for r in since} <= {"boot", "locked"}, {r["state"] for r in since}  # never moving by itself
    assert all(r["femur"]["output_duty"] == 0.0 and r["tibia"]["output_duty"] == 0.0 for r in since)
    assert_webapp_has_the_gateways_records(rig, run)
    gap = largest_gap(state_times_s(records))
    assert gap < 0.5, f"the stored reports before the crash have a {gap:.3f} s hole"
    print(f"device crash: run {done['state']} {noticed_s:.2f} s after the kill ({done['reason']}); "
          f"largest gap between stored reports {gap * 1000:.0f} ms")
