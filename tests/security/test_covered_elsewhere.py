"""The security properties tested outside tests/security (docs/SECURITY.md
lists them): this checks those tests are still there, so removing one is a
failure here and not a silent hole."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

ELSEWHERE = {
    "tests/webapp/test_web_authorization.py": [
        "test_only_login_and_the_landing_page_are_public",
        "test_every_protected_route_refuses_an_anonymous_request",
        "test_every_route_refuses_the_roles_it_does_not_name",
        "test_every_state_changing_route_needs_the_csrf_header_with_the_cookie",
    ],
    "tests/teach/test_teach_web.py": [
        "test_teach_is_refused_without_the_therapist_role",
        "test_a_cookie_websocket_needs_this_sites_origin",
        "test_viser_listens_on_loopback_only",
        "test_the_share_tunnel_is_refused_by_the_proxy_and_by_viser",
    ],
    "tests/deploy/test_zenoh_acl.py": [
        "test_a_monitor_may_not_send_commands_nor_jog",
        "test_a_monitor_may_not_publish_or_serve_as_a_device",
        "test_a_session_without_valid_credentials_is_refused",
    ],
    "tests/webapp/test_web_login_throttle.py": [],
    "device/fuzz/fuzz_protocol.cpp": [],
}


@pytest.mark.parametrize("path", sorted(ELSEWHERE))
def test_the_security_tests_named_in_the_docs_are_still_there(path) -> None:
    file = ROOT / path
    assert file.is_file(), f"{path} is gone: update docs/SECURITY.md and this list"
    if path.endswith(".py"):
        names = {node.name for node in ast.walk(ast.parse(file.read_text())) if isinstance(node, ast.FunctionDef)}
        missing = [name for name in ELSEWHERE[path] if name not in names]
        assert not missing, f"{path} no longer has {missing}: update docs/SECURITY.md and this list"
    assert path in (ROOT / "docs" / "SECURITY.md").read_text(), f"docs/SECURITY.md does not mention {path}"
