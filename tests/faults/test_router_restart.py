"""The Zenoh router killed mid-run and restarted on its port.

Documented outcome (gateway/README.md: the serial link and the job do not
depend on Zenoh; every message is recorded before it is published;
``follow()`` refills any hole from ``history``): the job runs on to its
end while gateway and webapp have no router; both clients reconnect by
themselves; the webapp backfills what it missed and the run ends
``completed`` with exactly the gateway's records, no hole.
"""

from __future__ import annotations

import time

from rig import Rig, assert_webapp_has_the_gateways_records, largest_gap, state_times_s, wait_for


def test_the_run_completes_and_is_stored_whole_across_a_router_restart(rig: Rig) -> None:
    run = rig.run_under_way(0.1)
    killed_at = rig.kill("router")
    time.sleep(2.0)  # the job goes on with no router
    rig.start_router()
    down_s = time.monotonic() - killed_at
    done = rig.wait_run(run["id"], lambda r: r["state"] in ("completed", "failed", "interrupted", "cancelled"), 60,
                        "the end")
    assert done["state"] == "completed", (done["reason"], rig.device())
    report = assert_webapp_has_the_gateways_records(rig, run)
    assert report["executed_s"] >= report["planned_s"] - 0.1
    gap = largest_gap(state_times_s(rig.gateway_records(run["job_id"])))
    assert gap < 0.5, f"the gateway's reports of the run have a {gap:.3f} s hole (router down {down_s:.1f} s)"
    back = wait_for(lambda: rig.device().get("present"), 30)
    assert back, "the webapp never saw the device again"
    print(f"router down {down_s:.1f} s; run completed; largest gap between stored device reports {gap * 1000:.0f} ms")
