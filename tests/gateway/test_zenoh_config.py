"""Zenoh configs: loopback defaults, scouting always off, unsafe user files refused with a clear message."""

from __future__ import annotations

import argparse
import json
from importlib import resources

import pytest
import zenoh

from rehap_gateway.api.zenoh_config import (
    DEFAULT_ENDPOINT,
    ZenohConfigError,
    ZenohSettings,
    add_zenoh_arguments,
    build_config,
    load_config_file,
    settings_from_args,
)

from test_zenoh_helpers import endpoint, free_port


def _get(config: zenoh.Config, key: str):
    return json.loads(config.get_json(key))


def _assert_scouting_off(config: zenoh.Config) -> None:
    assert _get(config, "scouting/multicast/enabled") is False
    assert _get(config, "scouting/gossip/enabled") is False


def test_the_default_gateway_config_is_a_loopback_router_that_never_scouts() -> None:
    config = build_config()
    _assert_scouting_off(config)
    assert _get(config, "mode") == "router"
    assert _get(config, "listen/endpoints") == [DEFAULT_ENDPOINT] == ["tcp/127.0.0.1:7447"]


def test_the_default_client_connects_to_the_local_gateway_and_listens_nowhere() -> None:
    config = build_config(ZenohSettings.for_client())
    _assert_scouting_off(config)
    assert _get(config, "mode") == "client"
    assert _get(config, "connect/endpoints") == [DEFAULT_ENDPOINT]
    assert _get(config, "listen/endpoints") == []


def test_a_router_that_only_connects_out_does_not_listen_on_every_interface() -> None:
    config = build_config(ZenohSettings(mode="peer", connect=["tcp/127.0.0.1:7000"]))
    assert _get(config, "listen/endpoints") == []


def _write(tmp_path, text: str):
    path = tmp_path / "zenoh.json5"
    path.write_text(text)
    return str(path)


SCOUTING_OFF = "scouting: {multicast: {enabled: false}, gossip: {enabled: false}}"


@pytest.mark.parametrize(
    "text, complaint",
    [
        ('{mode: "client", connect: {endpoints: ["tcp/127.0.0.1:7447"]}}', "multicast scouting on"),
        ('{mode: "client", connect: {endpoints: ["tcp/127.0.0.1:7447"]}, scouting: {multicast: {enabled: true}, gossip: {enabled: false}}}', "multicast"),
        ('{mode: "client", connect: {endpoints: ["tcp/127.0.0.1:7447"]}, scouting: {multicast: {enabled: false}}}', "gossip"),
        ('{mode: "router", %s}' % SCOUTING_OFF, "no listen endpoints"),
        ('{mode: "client", %s}' % SCOUTING_OFF, "no endpoints at all"),
        ('{mode: "client", connect: {endpoints: ["127.0.0.1:7447"]}, %s}' % SCOUTING_OFF, "protocol"),
        ('{mode: "client", scouting_typo: 1}', "not valid"),
        ("{mode: ", "not valid"),
    ],
)
def test_a_user_file_that_scouts_or_names_no_endpoints_is_refused_saying_why(tmp_path, text, complaint) -> None:
    with pytest.raises(ZenohConfigError, match=complaint):
        build_config(ZenohSettings(mode=None, config_file=_write(tmp_path, text)))


def test_a_missing_file_is_refused_with_its_name(tmp_path) -> None:
    with pytest.raises(ZenohConfigError, match="cannot read"):
        load_config_file(tmp_path / "nope.json5")


def test_flags_override_a_valid_files_endpoints_and_mode(tmp_path) -> None:
    path = _write(tmp_path, '{mode: "router", listen: {endpoints: ["tcp/127.0.0.1:7447"]}, %s}' % SCOUTING_OFF)
    config = build_config(ZenohSettings(mode=None, config_file=path, listen=["tcp/127.0.0.1:7500"]))
    assert _get(config, "listen/endpoints") == ["tcp/127.0.0.1:7500"] and _get(config, "mode") == "router"
    config = build_config(ZenohSettings(mode="client", config_file=path, connect=["tcp/127.0.0.1:7500"]))
    assert _get(config, "mode") == "client"


def test_the_shipped_example_configs_all_pass_validation() -> None:
    examples = resources.files("rehap_gateway.api").joinpath("zenoh_examples")
    names = sorted(p.name for p in examples.iterdir() if p.name.endswith(".json5"))
    assert names == ["client.json5", "clinic-tls.json5", "gateway.json5"]
    for name in names:
        config = load_config_file(str(examples.joinpath(name)))
        _assert_scouting_off(config)


def test_credentials_and_tls_go_where_zenoh_reads_them(tmp_path) -> None:
    for name in ("ca.pem", "me.pem", "me.key"):
        (tmp_path / name).write_text("x")
    config = build_config(ZenohSettings(
        mode="router", listen=["tls/127.0.0.1:7448"], user="gw", password="secret",
        tls_root_ca=str(tmp_path / "ca.pem"), tls_certificate=str(tmp_path / "me.pem"),
        tls_private_key=str(tmp_path / "me.key"), tls_mtls=True,
    ))
    assert _get(config, "transport/auth/usrpwd/user") == "gw"
    tls = _get(config, "transport/link/tls")
    assert tls["root_ca_certificate"].endswith("ca.pem") and tls["enable_mtls"] is True
    assert tls["connect_certificate"].endswith("me.pem")
    with pytest.raises(ZenohConfigError, match="without a password"):
        build_config(ZenohSettings(user="gw"))
    with pytest.raises(ZenohConfigError, match="does not exist"):
        build_config(ZenohSettings(tls_root_ca=str(tmp_path / "missing.pem")))


def test_the_same_flags_build_the_same_settings_on_every_command(monkeypatch) -> None:
    parser = argparse.ArgumentParser()
    add_zenoh_arguments(parser, default_mode="client")
    monkeypatch.setenv("REHAP_ZENOH_PASSWORD", "pw")
    args = parser.parse_args(["--connect", "tcp/127.0.0.1:1", "--connect", "tcp/127.0.0.1:2", "--zenoh-user", "me"])
    settings = settings_from_args(args)
    assert settings.mode == "client" and settings.connect == ["tcp/127.0.0.1:1", "tcp/127.0.0.1:2"]
    assert (settings.user, settings.password) == ("me", "pw")


def test_a_built_config_opens_real_sessions_that_talk_on_loopback() -> None:
    port = free_port()
    router = zenoh.open(build_config(ZenohSettings.for_gateway(listen=[endpoint(port)])))
    client = zenoh.open(build_config(ZenohSettings.for_client([endpoint(port)])))
    try:
        got = []
        sub = client.declare_subscriber("rehap/t/x", lambda s: got.append(s.payload.to_bytes()))
        import time

        time.sleep(0.2)
        router.put("rehap/t/x", b"hi")
        deadline = time.monotonic() + 3
        while not got and time.monotonic() < deadline:
            time.sleep(0.01)
        assert got == [b"hi"]
        sub.undeclare()
    finally:
        client.close()
        router.close()
