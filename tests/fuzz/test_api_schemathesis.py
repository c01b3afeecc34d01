"""The REST API against its own OpenAPI spec (schemathesis): no request, valid
or not, gets a server error.

The app is the real one on uvicorn on 127.0.0.1 (``served``), with a real
SQLite database and no Zenoh, a patient and a routine stored (valid requests
aim their path ids at them). Each operation is fuzzed in both of
schemathesis' modes (valid and invalid requests) by a role its route allows
(read from the route table, by tests/webapp/test_web_authorization.py), so the requests reach the handlers; the roles take turns across
operations, valid requests carry a Bearer token and invalid ones the
browser's session cookie with its CSRF header, so every role and both ways
of signing in are used. (Refusals before the handler — anonymous, wrong
role, no CSRF — are the security tests'.) ``EXAMPLES`` bounds the run: one to two
minutes on a loaded 2-core machine.

A 5xx fails the test, except the one the app documents for running without
devices: 503 "the webapp is not connected to Zenoh" on device routes.
"""

from __future__ import annotations

import os
from collections import Counter

import schemathesis
from hypothesis import HealthCheck, given, settings
from hypothesis.errors import Unsatisfiable
from schemathesis import GenerationMode

from fuzz_test_fixtures import PATIENT, routes

from rehap_webapp.db.models import ROLES

# the suite's run is the same every time; REHAP_FUZZ_EXAMPLES=N makes a longer, random one (docs/SECURITY.md)
SEARCH = "REHAP_FUZZ_EXAMPLES" in os.environ
EXAMPLES = int(os.environ.get("REHAP_FUZZ_EXAMPLES", "6"))
NO_ZENOH = "the webapp is not connected to Zenoh"


def _allowed_roles(app) -> dict[tuple[str, str], list[str]]:
    """(METHOD, path) -> the roles that may call it ([] for a public route)."""
    return {(method, path): sorted(need.roles) if need else [] for method, path, kind, need in routes(app) if kind == "http"}


def _server_error(response) -> str | None:
    if response.status_code < 500 or (response.status_code == 503 and NO_ZENOH in response.text):
        return None
    return f"{response.status_code} {response.text[:300]}"


def _seed(served) -> dict[str, int]:
    session, headers = served.session(), {"Authorization": f"Bearer {served.token('therapist')}"}
    patient = session.post(f"{served.url}/api/patients", json=PATIENT, headers=headers, timeout=30)
    routine = session.post(f"{served.url}/api/routines", json={"name": "seed", "text": "t1a10b10\nd1\n"},
                           headers=headers, timeout=30)
    assert patient.status_code == routine.status_code == 201, (patient.text, routine.text)
    return {"patient_id": patient.json()["id"], "routine_id": routine.json()["id"], "version": 1}


def test_no_generated_request_gets_a_server_error(served) -> None:
    known_ids = _seed(served)
    tokens = {role: {"Authorization": f"Bearer {served.token(role)}"} for role in ROLES}
    cookies = {}
    for role in ROLES:
        cookie, csrf = served.login(role)
        cookies[role] = {"Cookie": f"rehap_session={cookie}", "X-CSRF-Token": csrf}
    allowed = _allowed_roles(served.app)
    session = served.session()
    schema = schemathesis.openapi.from_dict(session.get(f"{served.url}/openapi.json", timeout=30).json())
    sent, errors, turn = Counter(), [], 0
    for result in schema.get_all_operations():
        operation = result.ok()
        roles = allowed[(operation.method.upper(), operation.path)]
        for mode in (GenerationMode.POSITIVE, GenerationMode.NEGATIVE):
            role = roles[turn % len(roles)] if roles else None
            turn += 1
            headers = {} if role is None else (tokens if mode is GenerationMode.POSITIVE else cookies)[role]
            fixed = None
            if mode is GenerationMode.POSITIVE:
                fixed = {p.name: known_ids[p.name] for p in operation.path_parameters if p.name in known_ids} or None

            @settings(max_examples=EXAMPLES, deadline=None, database=None, derandomize=not SEARCH,
                      suppress_health_check=list(HealthCheck))
            @given(operation.as_strategy(generation_mode=mode, path_parameters=fixed))
            def run(case) -> None:
                response = case.call(base_url=served.url, session=session, headers=headers, timeout=30)
                sent[role] += 1
                problem = _server_error(response)
                if problem is not None:
                    errors.append(f"{case.method} {case.formatted_path} as {role} ({mode}): {problem}")

            try:
                run()
            except Unsatisfiable:
                if mode is GenerationMode.POSITIVE:
                    raise
                # nothing of this operation can be made invalid (no parameters, no body)
    assert not errors, f"{len(errors)} server errors:\n" + "\n".join(errors[:20])
    assert len(allowed) >= 40 and all(sent[role] >= 3 * EXAMPLES for role in ROLES), (len(allowed), sent)
    print(f"schemathesis: {sum(sent.values())} requests, {dict(sent)}")
