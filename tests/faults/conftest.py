"""The fault suite shares one rig (router, simulator, gateway, webapp) for the
whole directory: starting the four costs more than most faults. Each test
begins with ``rig.ready()`` and leaves every process running again (it
restarts what it killed), so the tests do not depend on their order.
"""

from __future__ import annotations

from typing import Iterator

import pytest

from rig import PATIENT, ROUTINE, THERAPIST, Rig, find_sim


@pytest.fixture(scope="session")
def rig(tmp_path_factory) -> Iterator[Rig]:
    sim = find_sim()
    if sim is None:
        pytest.skip("rehap-sim is not built (make device, or set REHAP_SIM): the fault suite needs it")
    from argon2 import PasswordHasher

    import rehap_webapp.auth as auth
    from rehap_webapp.db.engine import Database

    r = Rig(tmp_path_factory.mktemp("faults"), sim)
    try:
        db = Database(r.web_db_url)
        db.migrate()
        cheap, auth._hasher = auth._hasher, PasswordHasher(time_cost=1, memory_cost=1024, parallelism=1)
        try:  # the hash carries its costs: the webapp checks the login cheaply too
            with db.sessions() as session:
                auth.create_user(session, THERAPIST[0], "therapist", THERAPIST[1])
                session.commit()
        finally:
            auth._hasher = cheap
        db.close()
        r.start_router()
        r.start_sim()
        r.start_gateway()
        r.start_web()
        r.patient_id = r.http.post("/api/patients", json=PATIENT).json()["id"]
        r.routine_id = r.http.post("/api/routines", json={"name": "faults", "text": ROUTINE}).json()["id"]
        yield r
    finally:
        r.stop()
