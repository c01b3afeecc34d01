"""The examples for a gateway on its own box: the systemd unit, the udev rule,
the box's Zenoh config. Their command line is parsed by the real `rehap
gateway` parser, the config by the project's own check."""

from __future__ import annotations

import argparse
import pathlib
import re
import shlex

from rehap_gateway.api.zenoh_config import load_config_file
from rehap_gateway.cli import register_gateway

REPO = pathlib.Path(__file__).resolve().parents[2]
UNIT = (REPO / "deploy/systemd/rehap-gateway@.service").read_text()
RULE = (REPO / "deploy/udev/99-rehap-due.rules").read_text()


def unit_value(key: str) -> str:
    joined = re.sub(r"\\\n\s*", " ", UNIT)
    return re.search(rf"^{key}=(.*)$", joined, re.M).group(1)


def test_the_units_command_line_is_one_rehap_gateway_accepts() -> None:
    argv = shlex.split(unit_value("ExecStart"))
    assert argv[0] == "/opt/rehap/deploy/docker/entrypoint.sh" and (REPO / "deploy/docker/entrypoint.sh").exists()
    assert argv[1:3] == ["/opt/rehap/.venv/bin/rehap", "gateway"]
    filled = [a.replace("%i", "rig-1").replace("%S", "/var/lib").replace("${REHAP_SERIAL}", "/dev/rehap-due-X")
              .replace("${REHAP_ZENOH_CONFIG}", "/etc/rehap/zenoh-gateway.json5") for a in argv[3:]]
    parser = argparse.ArgumentParser()
    register_gateway(parser.add_subparsers())
    args = parser.parse_args(["gateway", *filled])
    assert (args.device_id, args.zenoh_user, args.serial) == ("rig-1", "gateway-rig-1", "/dev/rehap-due-X")
    assert args.zenoh_config and not args.listen and not args.connect
    assert unit_value("Environment") == "REHAP_ZENOH_PASSWORD_FILE=%d/zenoh-password"
    assert unit_value("LoadCredential").startswith("zenoh-password:")
    assert unit_value("User") == "rehap" and unit_value("DevicePolicy") == "closed"


def test_the_box_zenoh_config_has_scouting_off_and_names_the_router() -> None:
    config = load_config_file(REPO / "deploy/zenoh/gateway-box.json5")
    assert config.get_json("mode") == '"client"'
    assert config.get_json("connect/endpoints") == '["tls/192.0.2.10:7447"]'  # TEST-NET: a placeholder


def test_the_udev_rule_names_the_dues_native_port_and_never_opens_it() -> None:
    rule = re.sub(r"\\\n\s*", " ", "\n".join(l for l in RULE.splitlines() if not l.startswith("#")))
    assert 'ATTRS{idVendor}=="2341"' in rule and 'ATTRS{idProduct}=="003e"' in rule
    assert 'SYMLINK+="rehap-due-%s{serial}"' in rule
    assert 'ENV{ID_MM_DEVICE_IGNORE}="1"' in rule
    assert "RUN" not in rule and "1200" not in rule
    assert "1200" in RULE and "1200" in UNIT  # both say why
