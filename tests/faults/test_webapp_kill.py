"""The webapp SIGKILLed mid-run, then restarted on the same database.

Documented outcome (webapp/recorder.py, DESIGN §8): the webapp is not in
the motion path, so the gateway runs the job on to its end; restarted, the
webapp backfills what it missed from the gateway's history, and the run
ends ``completed`` with exactly the gateway's records, no hole.
"""

from __future__ import annotations

import time

from rig import Rig, assert_webapp_has_the_gateways_records, largest_gap, state_times_s


def test_the_run_completes_and_is_stored_whole_across_a_webapp_kill(rig: Rig) -> None:
    run = rig.run_under_way(0.1)
    killed_at = rig.kill("web")
    time.sleep(2.0)  # the job goes on without the webapp
    rig.start_web(rig.web_env)
    down_s = time.monotonic() - killed_at
    done = rig.wait_run(run["id"], lambda r: r["state"] in ("completed", "failed", "interrupted", "cancelled"), 60,
                        "the end")
    assert done["state"] == "completed", done["reason"]
    report = assert_webapp_has_the_gateways_records(rig, run)
    assert report["executed_s"] >= report["planned_s"] - 0.1
    # motion went on while the webapp was away: the device's own reports have no hole
    gap = largest_gap(state_times_s(rig.gateway_records(run["job_id"])))
    assert gap < 0.5, f"the gateway's reports of the run have a {gap:.3f} s hole (webapp down {down_s:.1f} s)"
    print(f"webapp down {down_s:.1f} s; largest gap between stored device reports {gap * 1000:.0f} ms")
