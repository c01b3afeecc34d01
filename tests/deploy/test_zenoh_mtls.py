"""mTLS, the documented alternative to passwords, for real: certificates made
at test time by deploy/make-certs.sh (the script deploy/README.md gives), the
shipped router config switched over as the README says (tls/ listener,
enable_mtls, no usrpwd, each subject matched by cert_common_names instead of
usernames), on a live router on 127.0.0.1. Skipped without openssl."""

from __future__ import annotations

import json
import os
import pathlib
import shutil
import socket
import subprocess
import time

import pytest
import zenoh

from rehap_gateway.api.zenoh_config import load_config_file

REPO = pathlib.Path(__file__).resolve().parents[2]
SCOUTING_OFF = {"multicast": {"enabled": False}, "gossip": {"enabled": False}}

pytestmark = pytest.mark.skipif(shutil.which("openssl") is None, reason="openssl is not installed")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_with_mtls_only_the_webapps_certificate_may_send_commands(tmp_path) -> None:
    subprocess.run(["bash", str(REPO / "deploy/make-certs.sh"), "webapp", "gateway-sim1", "monitor"], check=True,
                   env={**os.environ, "REHAP_TLS_DIR": str(tmp_path)}, capture_output=True, timeout=30)
    tls = lambda **kw: {"root_ca_certificate": str(tmp_path / "ca.pem"), "enable_mtls": True, **kw}  # noqa: E731
    endpoint = f"tls/127.0.0.1:{free_port()}"
    router = load_config_file(REPO / "deploy/zenoh/router.json5")
    acl = json.loads(router.get_json("access_control"))
    for subject in acl["subjects"]:
        subject["cert_common_names"] = subject.pop("usernames")
    router.insert_json5("access_control", json.dumps(acl))
    router.insert_json5("transport/auth/usrpwd/dictionary_file", "null")
    router.insert_json5("listen/endpoints", json.dumps([endpoint]))
    router.insert_json5("transport/link/tls", json.dumps(tls(listen_certificate=str(tmp_path / "router.pem"),
                                                             listen_private_key=str(tmp_path / "router.key"))))

    def client(identity: str | None) -> zenoh.Config:
        link = tls(connect_certificate=str(tmp_path / f"{identity}.pem"),
                   connect_private_key=str(tmp_path / f"{identity}.key")) if identity else tls()
        return zenoh.Config.from_json5(json.dumps({"mode": "client", "connect": {"endpoints": [endpoint]},
                                                   "scouting": SCOUTING_OFF, "transport": {"link": {"tls": link}}}))

    sessions = []
    try:
        sessions.append(zenoh.open(router))
        gateway, webapp, monitor = (zenoh.open(client(i)) for i in ("gateway-sim1", "webapp", "monitor"))
        sessions += [gateway, webapp, monitor]
        heard: list[bytes] = []
        queryable = gateway.declare_queryable(
            "rehap/x/cmd", lambda q: (heard.append(q.payload.to_bytes()), q.reply(q.key_expr, b'{"status": "ok"}')))
        try:
            time.sleep(0.3)
            assert [r.ok.payload.to_bytes() for r in webapp.get("rehap/x/cmd", payload=b"web", timeout=3) if r.ok] \
                == [b'{"status": "ok"}']
            assert list(monitor.get("rehap/x/cmd", payload=b"monitor", timeout=1)) == []
            assert heard == [b"web"]
        finally:
            queryable.undeclare()
        with pytest.raises(zenoh.ZError):  # no client certificate: no session
            zenoh.open(client(None)).close()
    finally:
        for session in reversed(sessions):
            session.close()
