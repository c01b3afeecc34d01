"""The webapp's disk fills up mid-run, then has room again.

The "disk" is the webapp process's file-size limit (RLIMIT_FSIZE, lowered
and raised again on the running process with prlimit): no file it writes
may grow, exactly as on a full disk, with no root and no mount needed.
(A real tmpfs needs a mount namespace, which the tests' loopback-only
namespace does not give.)

Documented outcome: motion does not depend on the webapp, so the job runs
to its end; every API write is refused with a clear error saying the
database could not write and nothing was changed; no transaction is half
applied (``PRAGMA integrity_check`` is ``ok``, the refused patient does not
exist); once there is room again the recorder's retried batches land and
the run is stored whole, with exactly the gateway's records.
"""

from __future__ import annotations

import resource
import sqlite3
import time

from rig import PATIENT, Rig, assert_webapp_has_the_gateways_records, wait_for

FINAL = ("completed", "failed", "interrupted", "cancelled")


def _file_size(path) -> int:
    return path.stat().st_size if path.exists() else 0


def test_a_full_disk_gives_clear_errors_corrupts_nothing_and_loses_no_record(rig: Rig) -> None:
    run = rig.run_under_way(0.1)
    pid = rig.procs["web"].pid
    wal = rig.web_db_path.with_name(rig.web_db_path.name + "-wal")
    limit = _file_size(wal) or _file_size(rig.web_db_path)
    _, hard = resource.prlimit(pid, resource.RLIMIT_FSIZE)
    refused: list[tuple[str, int, str]] = []
    accepted: list[str] = []
    resource.prlimit(pid, resource.RLIMIT_FSIZE, (limit, hard))
    try:
        full_at = time.monotonic()

        def one_refused() -> bool:
            identifier = f"MRN-FULL-{len(refused) + len(accepted)}"
            reply = rig.http.post("/api/patients", json={**PATIENT, "identifier": identifier})
            if reply.status_code == 201:
                accepted.append(identifier)
                return False
            refused.append((identifier, reply.status_code, reply.json().get("detail", "")))
            return True

        assert wait_for(one_refused, 30, 0.2), f"nothing was refused with the files capped at {limit} bytes"
        refused_after_s = time.monotonic() - full_at
        identifier, status, detail = refused[0]
        assert status == 507 and "disk" in detail and "nothing was changed" in detail, (status, detail)
        # the job does not wait for the webapp: it ends on the gateway while the disk is full
        assert wait_for(lambda: rig.gateway_job_state(run["job_id"]) in FINAL, 60), rig.gateway_job_state(run["job_id"])
        assert rig.run(run["id"])["state"] == "running"  # the webapp could not store the end yet
    finally:
        resource.prlimit(pid, resource.RLIMIT_FSIZE, (hard, hard))
    done = rig.wait_run(run["id"], lambda r: r["state"] in FINAL, 60, "the end, once there is room")
    assert done["state"] == "completed", done["reason"]
    assert_webapp_has_the_gateways_records(rig, run)
    names = {p["identifier"] for p in rig.http.get("/api/patients").json()}
    assert identifier not in names and set(accepted) <= names  # a refused write left nothing behind
    with sqlite3.connect(f"file:{rig.web_db_path}?mode=ro", uri=True, timeout=10) as db:
        assert db.execute("PRAGMA integrity_check").fetchall() == [("ok",)]
    print(f"disk full: first write refused {refused_after_s:.2f} s after the cap ({status}: {detail}); "
          f"{len(accepted)} accepted before; run completed and stored whole once there was room")
