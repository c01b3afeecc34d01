"""`rehap gateway` and `rehap monitor` argument handling: refuse bad input before opening anything."""

from __future__ import annotations

import argparse
import subprocess
import sys

import pytest

from rehap_gateway.cli import default_db_path, register


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "rehap_gateway.cli", *args], capture_output=True, text=True, timeout=60)


def test_both_subcommands_register_on_the_rehap_dispatcher() -> None:
    parser = argparse.ArgumentParser(prog="rehap")
    register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["gateway", "--serial", "socket://127.0.0.1:1", "--device-id", "rig-1",
                              "--listen", "tcp/127.0.0.1:7450", "--connect", "tcp/127.0.0.1:7451",
                              "--connect", "tcp/127.0.0.1:7452", "--db", "/tmp/x.db"])
    assert (args.serial, args.device_id, args.db) == ("socket://127.0.0.1:1", "rig-1", "/tmp/x.db")
    assert args.listen == ["tcp/127.0.0.1:7450"] and args.connect == ["tcp/127.0.0.1:7451", "tcp/127.0.0.1:7452"]
    assert callable(args.run)
    monitor = parser.parse_args(["monitor"])
    assert monitor.device_id is None and callable(monitor.run)


def test_the_gateway_refuses_a_scouting_zenoh_config_before_opening_the_serial_port(tmp_path) -> None:
    config = tmp_path / "z.json5"
    config.write_text('{mode: "router", listen: {endpoints: ["tcp/127.0.0.1:7449"]}}')
    result = _run("gateway", "--serial", "/dev/does-not-exist", "--device-id", "rig-1", "--zenoh-config", str(config))
    assert result.returncode == 2 and "multicast" in result.stderr and "scouting" in result.stderr


def test_the_gateway_refuses_a_bad_endpoint_and_a_bad_device_id() -> None:
    bad_endpoint = _run("gateway", "--serial", "x", "--device-id", "rig-1", "--listen", "0.0.0.0:7447")
    assert bad_endpoint.returncode == 2 and "PROTOCOL/ADDRESS:PORT" in bad_endpoint.stderr
    bad_id = _run("gateway", "--serial", "x", "--device-id", "rig/1")
    assert bad_id.returncode == 2 and "device id" in bad_id.stderr


def test_the_monitor_gives_up_clearly_when_no_router_is_reachable() -> None:
    from test_zenoh_helpers import endpoint, free_port

    result = _run("monitor", "rig-1", "--connect", endpoint(free_port()), "--wait", "0.5")
    assert result.returncode == 2 and "no Zenoh router reachable" in result.stderr


def test_the_default_recording_lives_in_the_state_directory(monkeypatch, tmp_path) -> None:
    monkeypatch.setenv("XDG_STATE_HOME", str(tmp_path))
    assert default_db_path("rig-1") == tmp_path / "rehap" / "gateway-rig-1.sqlite3"


@pytest.mark.parametrize("command", ["gateway", "monitor"])
def test_every_command_that_opens_a_session_takes_the_same_zenoh_flags(command) -> None:
    help_text = _run(command, "--help").stdout
    for flag in ("--listen", "--connect", "--zenoh-config", "--zenoh-mode", "--zenoh-user", "--zenoh-tls-ca"):
        assert flag in help_text
