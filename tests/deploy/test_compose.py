"""docker-compose.yml and the image, checked without a Docker engine.

The file is parsed with PyYAML (pinned) rather than Debian's `docker-compose
config`: bookworm ships compose v1 (1.29, Python, end of life), whose schema
is not the v2 one clinics run, and installing it would bring a second YAML
stack into the system just to parse a file; these checks need the parsed
structure, not compose's interpolation. What is checked:

- every published port is bound to 127.0.0.1; no host networking;
- every Zenoh config a service uses passes the project's own check (multicast
  scouting and gossip off, endpoints named) and names a compose service;
- every Rehap service authenticates to Zenoh, with a password from a secret,
  as an identity the router's access control knows; only the webapp's
  identity may send commands;
- the `sim` profile runs rehap-sim and a gateway that connects to it;
- the image installs what the tests install: its build runs the project's
  tools/system-deps.sh and `make sim`, and `make test` depends on the same
  install rule (constraints.txt, requirements-dev.txt).
"""

from __future__ import annotations

import fnmatch
import json
import pathlib
import re
import shlex

import pytest
import yaml

from rehap_gateway.api.zenoh_config import load_config_file

REPO = pathlib.Path(__file__).resolve().parents[2]
COMPOSE = yaml.safe_load((REPO / "docker-compose.yml").read_text())
SERVICES: dict[str, dict] = COMPOSE["services"]
DOCKERFILE = REPO / "deploy/docker/Dockerfile"
ROUTER = load_config_file(REPO / "deploy/zenoh/router.json5")
ACL = json.loads(ROUTER.get_json("access_control"))


def rehap_services() -> dict[str, list[str]]:
    """Services running a `rehap` command, with their argv."""
    return {name: s["command"] for name, s in SERVICES.items() if s.get("command", [None])[0] == "rehap"}


def flag(argv: list[str], name: str) -> str | None:
    return argv[argv.index(name) + 1] if name in argv else None


def config_file(service: dict, target: str) -> pathlib.Path:
    for entry in service.get("configs", []):
        if entry["target"] == target:
            return REPO / COMPOSE["configs"][entry["source"]]["file"]
    raise AssertionError(f"no config is mounted at {target}")


def endpoints(config) -> list[str]:
    found = []
    for key in ("listen/endpoints", "connect/endpoints"):
        value = json.loads(config.get_json(key))
        found += value if isinstance(value, list) else [e for v in value.values() for e in v]
    return found


def published(service: dict) -> list[tuple[str | None, str]]:
    """(host ip, the rest) for every published port, short or long syntax."""
    out = []
    for port in service.get("ports", []):
        if isinstance(port, dict):
            out.append((port.get("host_ip"), str(port.get("published"))))
        else:
            parts = str(port).split(":")
            out.append((parts[0] if len(parts) == 3 else None, ":".join(parts[-2:])))
    return out


# ---- the network -------------------------------------------------------------


@pytest.mark.parametrize("name", sorted(SERVICES))
def test_every_published_port_is_on_the_hosts_loopback_only(name) -> None:
    service = SERVICES[name]
    assert service.get("network_mode") != "host" and not service.get("privileged")
    for host_ip, rest in published(service):
        assert host_ip == "127.0.0.1", f"{name} publishes {rest} on {host_ip or 'every interface'}"


def test_the_router_is_the_official_image_at_the_pinned_zenoh_version() -> None:
    pin = re.search(r"^eclipse-zenoh==(\S+)$", (REPO / "constraints.txt").read_text(), re.M).group(1)
    router = SERVICES["zenoh"]
    assert router["image"] == f"eclipse/zenoh:{pin}"
    assert router["command"][:2] == ["-c", "/etc/zenoh/router.json5"]
    assert config_file(router, "/etc/zenoh/router.json5") == REPO / "deploy/zenoh/router.json5"
    listen = json.loads(ROUTER.get_json("listen/endpoints"))
    assert listen == ["tcp/0.0.0.0:7447"]  # the container's network; published on 127.0.0.1 only
    assert published(router) == [("127.0.0.1", "7447:7447")]
    assert json.loads(ROUTER.get_json("plugins_loading/enabled")) is False  # no REST plugin, no other port


@pytest.mark.parametrize("name", sorted(rehap_services()))
def test_every_zenoh_config_a_service_uses_has_scouting_off_and_names_the_router(name) -> None:
    argv = rehap_services()[name]
    if argv[1] == "sim":
        assert "--zenoh-config" not in argv  # the simulator speaks the serial protocol, not Zenoh
        return
    path = config_file(SERVICES[name], flag(argv, "--zenoh-config"))
    config = load_config_file(path)  # the project's check: refuses scouting and unnamed endpoints
    for what in ("multicast", "gossip"):
        assert json.loads(config.get_json(f"scouting/{what}/enabled")) is False
    assert json.loads(config.get_json("mode")) == "client"
    assert not {"--listen", "--connect", "--zenoh-mode"} & set(argv)  # the file says it all
    for endpoint in endpoints(config):
        host = re.match(r"^tcp/([^:]+):(\d+)$", endpoint)
        assert host and host.group(1) in SERVICES and host.group(2) == "7447", endpoint


# ---- identities and secrets ----------------------------------------------------


def subjects_allowed(rule_id: str) -> set[str]:
    usernames = {s["id"]: set(s.get("usernames", [])) for s in ACL["subjects"]}
    return {u for p in ACL["policies"] if rule_id in p["rules"] for s in p["subjects"] for u in usernames[s]}


def rules_matching(message: str, flow: str, key: str) -> list[str]:
    return [r["id"] for r in ACL["rules"] if message in r["messages"] and flow in r["flows"]
            and key in r["key_exprs"] and r["permission"] == "allow"]


def test_only_the_webapps_identity_may_send_commands() -> None:
    sending = rules_matching("query", "ingress", "rehap/*/cmd")
    assert sending and set().union(*(subjects_allowed(r) for r in sending)) == {"webapp"}
    assert not any(any(k in ("**", "rehap/**", "rehap/*/*") for k in r["key_exprs"]) for r in ACL["rules"])
    assert ACL["default_permission"] == "deny"
    assert flag(SERVICES["webapp"]["command"], "--zenoh-user") == "webapp"


@pytest.mark.parametrize("name", sorted(n for n, a in rehap_services().items() if a[1] != "sim"))
def test_every_zenoh_service_authenticates_with_a_secret_the_router_knows(name) -> None:
    service, argv = SERVICES[name], rehap_services()[name]
    user = flag(argv, "--zenoh-user")
    assert user, f"{name} connects to Zenoh without --zenoh-user"
    known = {u for s in ACL["subjects"] for u in s.get("usernames", [])}
    assert user in known, f"{user} is in no subject of deploy/zenoh/router.json5"
    if argv[1] == "gateway":
        assert user in next(s["usernames"] for s in ACL["subjects"] if s["id"] == "gateways")
    secret_path = service["environment"]["REHAP_ZENOH_PASSWORD_FILE"]
    secret = secret_path.removeprefix("/run/secrets/")
    assert secret in service["secrets"] and secret in COMPOSE["secrets"]
    source = pathlib.Path(COMPOSE["secrets"][secret]["file"])
    assert source.parent == pathlib.Path("deploy/secrets") and source.name == f"{user}.password"
    assert "REHAP_ZENOH_PASSWORD" not in service["environment"]  # the password itself never sits in the file


def test_the_secrets_are_made_by_make_secrets_and_never_committed() -> None:
    assert "secrets/" in (REPO / "deploy/.gitignore").read_text().split()
    defaults = re.search(r"identities=\((\w[^)]*)\)$", (REPO / "deploy/make-secrets.sh").read_text(), re.M).group(1).split()
    users = {flag(a, "--zenoh-user") for a in rehap_services().values()} - {None}
    assert users <= set(defaults)
    assert COMPOSE["secrets"]["zenoh_users"]["file"] == "deploy/secrets/zenoh-users.txt"
    assert json.loads(ROUTER.get_json("transport/auth/usrpwd/dictionary_file")) == "/run/secrets/zenoh_users"
    for path in (REPO / "deploy").rglob("*"):
        if path.is_file() and "secrets" not in path.parts:
            assert not re.search(r"password\s*:\s*\"[^\"]+\"", path.read_text(errors="replace")), path


# ---- devices and the sim profile -------------------------------------------------


def test_the_sim_profile_runs_rehap_sim_and_a_gateway_connected_to_it() -> None:
    sims = {n: s for n, s in SERVICES.items() if "sim" in s.get("profiles", []) and s["command"][:2] == ["rehap", "sim"]}
    assert len(sims) == 1
    (sim_name, sim), = sims.items()
    port = flag(sim["command"], "--tcp").split(":")[-1]
    gateways = [n for n, s in SERVICES.items() if "sim" in s.get("profiles", []) and s["command"][1] == "gateway"]
    assert gateways
    for name in gateways:
        assert flag(SERVICES[name]["command"], "--serial") == f"socket://{sim_name}:{port}"
        assert sim_name in SERVICES[name]["depends_on"] and not SERVICES[name].get("devices")
    assert not sim.get("ports")  # the simulator is reached on the compose network only


def test_every_real_gateway_passes_its_serial_device_through() -> None:
    real = [n for n, a in rehap_services().items() if a[1] == "gateway" and "sim" not in SERVICES[n].get("profiles", [])]
    assert real
    for name in real:
        service, serial = SERVICES[name], flag(SERVICES[name]["command"], "--serial")
        targets = [d.rsplit(":", 1)[1] for d in service["devices"]]  # HOST:CONTAINER (HOST may be ${VAR:-...})
        assert serial in targets and service["environment"]["REHAP_SERIAL_DEVICE"] == serial
        assert service.get("profiles") == ["due"]  # `--profile sim` does not need a Due plugged in
        db = flag(service["command"], "--db")
        assert any(v.endswith(":" + str(pathlib.PurePosixPath(db).parent)) for v in service["volumes"])


def test_the_webapps_database_is_on_a_named_volume() -> None:
    webapp = SERVICES["webapp"]
    data_dir = flag(webapp["command"], "--data-dir")
    volume, target = webapp["volumes"][0].split(":")
    assert target == data_dir and volume in COMPOSE["volumes"]
    assert flag(webapp["command"], "--host") == "0.0.0.0"  # the container's network; published on 127.0.0.1


# ---- the image installs what the tests install ----------------------------------


def dockerfile_stages() -> list[list[str]]:
    stages: list[list[str]] = []
    text = re.sub(r"\\\n", " ", DOCKERFILE.read_text())
    for line in text.splitlines():
        line = line.strip()
        if line.startswith("FROM "):
            stages.append([])
        if stages and line and not line.startswith("#"):
            stages[-1].append(line)
    return stages


def make_prerequisites(target: str) -> list[str]:
    text = (REPO / "Makefile").read_text()
    match = re.search(rf"^{re.escape(target)}:(?!=)(.*)$", text, re.M)
    return match.group(1).split() if match else []  # a file with no rule: a leaf


def make_closure(target: str) -> set[str]:
    seen, todo = set(), [target]
    while todo:
        t = todo.pop()
        if t not in seen:
            seen.add(t)
            todo += [p for p in make_prerequisites(t) if not p.startswith("$(") or p == "$(INSTALLED)"]
    return seen


def test_the_image_is_built_by_the_projects_own_install_steps() -> None:
    build, runtime = dockerfile_stages()
    assert build[0].startswith("FROM debian:bookworm ") and runtime[0] == "FROM debian:bookworm-slim"
    runs = [shlex.split(line[4:]) for line in build if line.startswith("RUN ")]
    assert runs[0][:2] == ["bash", "tools/system-deps.sh"]
    assert runs[1][:2] == ["make", "sim"]
    assert "COPY . ." in build
    # `make test` installs through the same rules as the image's `make sim`
    assert {"sim", "install", "$(INSTALLED)"} <= make_closure("test")
    assert {"install", "$(INSTALLED)"} <= make_closure("sim")
    install = re.search(r"^\$\(INSTALLED\):.*\n((?:\t.*\n)+)", (REPO / "Makefile").read_text(), re.M).group(1)
    assert "bash tools/system-deps.sh" in install
    assert "-c constraints.txt -r requirements-dev.txt" in install
    # the runtime stage adds nothing to install but the venv's interpreter
    installs = [line for line in runtime if "apt-get install" in line or "pip" in line]
    assert len(installs) == 1 and re.search(r"--no-install-recommends python3(\s|$)", installs[0])


def test_the_build_context_keeps_what_the_install_needs_and_drops_local_state() -> None:
    patterns = [p for p in (REPO / "deploy/docker/Dockerfile.dockerignore").read_text().splitlines()
                if p and not p.startswith("#")]
    needed = ["Makefile", "constraints.txt", "requirements-dev.txt", "tools", "device", "routines", "gateway",
              "webapp", "deploy/docker/entrypoint.sh"]
    for path in needed:
        assert not any(fnmatch.fnmatch(path, p) for p in patterns), f"{path} is kept out of the image's build"
    for local in (".venv", "build", ".git", "deploy/secrets"):
        assert local in patterns
    for line in dockerfile_stages()[1]:
        if line.startswith("COPY ") and "--from=" not in line:
            assert (REPO / line.split()[1]).exists(), line


def test_the_image_matches_the_machine_the_tests_run_on() -> None:
    os_release = pathlib.Path("/etc/os-release")
    fields = dict(line.split("=", 1) for line in os_release.read_text().splitlines() if "=" in line) \
        if os_release.exists() else {}
    if fields.get("ID") != "debian":
        pytest.skip("not a Debian machine: nothing to compare the image's base with")
    assert fields.get("VERSION_CODENAME") == "bookworm", "deploy/docker/Dockerfile is on bookworm: move it along"
