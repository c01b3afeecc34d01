"""`rehap up` killed outright (SIGKILL: no chance to stop anything) takes its
simulator, gateway and webapp with it: nothing is left running, holding the
serial port, the Zenoh port or the database."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import find_sim, free_port

REHAP = [sys.executable, "-m", "rehap_routines.command_line"]


def _children_of(pid: int) -> list[int]:
    out = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                out.append(int(entry.name))
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def test_a_killed_rehap_up_leaves_no_child_running(tmp_path) -> None:
    if find_sim() is None:
        pytest.skip("rehap-sim is not built")
    env = os.environ | {"REHAP_SIM": str(find_sim())}
    up = subprocess.Popen([*REHAP, "up", "--data-dir", str(tmp_path / "data"), "--port", "0",
                           "--zenoh-port", str(free_port())], env=env, stdout=subprocess.PIPE,
                          stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.monotonic() + 90
        children: list[int] = []
        while time.monotonic() < deadline and len(children) < 3:
            children = _children_of(up.pid)
            time.sleep(0.2)
        assert len(children) >= 3, f"rehap up started {children}"
    finally:
        up.send_signal(signal.SIGKILL)
        up.wait(10)
    deadline = time.monotonic() + 15
    while time.monotonic() < deadline and any(_alive(c) for c in children):
        time.sleep(0.1)
    left = [c for c in children if _alive(c)]
    for c in left:
        os.kill(c, signal.SIGKILL)
    assert left == [], "children outlived a killed rehap up"
