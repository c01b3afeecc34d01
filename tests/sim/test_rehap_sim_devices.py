"""rehap-sim --devices N, the real binary: N independent devices served by one process, each on its own
TCP listener, speaking the protocol through the gateway's own codec."""

from __future__ import annotations

import contextlib
import os
import random
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from rehap_gateway.protocol.codec import decode_frame, encode_message_frame
from rehap_gateway.protocol.fault_codes import FaultCode
from rehap_gateway.protocol.frame import FrameDecoder
from rehap_gateway.protocol.messages import FaultRaised, IdentifyRequest, IdentifyResponse, StateReport

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "device" / "sim"))
import run_batch  # noqa: E402

DEVICES = 3
DEADLINE_S = 20.0  # generous: the machine may be busy; nothing here measures time


def sim_binary() -> str:
    explicit = os.environ.get("REHAP_SIM")
    if explicit and shutil.which(explicit):
        return explicit
    try:
        return run_batch.find_sim()
    except SystemExit:
        pytest.skip("rehap-sim is not built (make device)")


class Host:
    """A raw TCP host on one device: it identifies, then reads whatever the device sends."""

    def __init__(self, address: str) -> None:
        host, port = address.rsplit(":", 1)
        self.sock = socket.create_connection((host, int(port)), timeout=DEADLINE_S)
        self.sock.settimeout(0.05)
        self.decoder = FrameDecoder()
        self.closed_by_device = False

    def send(self, message) -> None:
        self.sock.sendall(b"\x7e" + encode_message_frame(0, message))

    def read(self) -> list:
        try:
            data = self.sock.recv(4096)
        except socket.timeout:
            return []
        if not data:
            self.closed_by_device = True
            return []
        return [decode_frame(f) for f in self.decoder.feed(data)]

    def identify(self) -> IdentifyResponse:
        nonce = random.getrandbits(32)
        self.send(IdentifyRequest(session_nonce=nonce))
        deadline = time.monotonic() + DEADLINE_S
        while time.monotonic() < deadline:
            for m in self.read():
                if isinstance(m, IdentifyResponse) and m.session_nonce == nonce:
                    return m
        raise AssertionError("no identify_response")

    def close(self) -> None:
        self.sock.close()


def report_times(hosts: list[Host], count: int) -> list[list[int]]:
    """Each host's device_time_us of the next ``count`` state reports it reads (read side by side)."""
    times: list[list[int]] = [[] for _ in hosts]
    deadline = time.monotonic() + DEADLINE_S
    while any(len(t) < count for t in times):
        assert time.monotonic() < deadline, f"state reports so far: {[len(t) for t in times]}"
        for host, seen in zip(hosts, times):
            seen.extend(m.device_time_us for m in host.read() if isinstance(m, StateReport))
    return times


def assert_unbroken(times: list[int]) -> None:
    """Reports at one steady period of device time: none lost, none repeated."""
    steps = {later - earlier for earlier, later in zip(times, times[1:])}
    assert len(steps) == 1 and steps.pop() > 0, f"device times {times}"


@contextlib.contextmanager
def running(count: int, *args: str):
    """rehap-sim --devices ``count`` ``args``: the process and its first ``count`` lines; killed if still there."""
    proc = subprocess.Popen([sim_binary(), "--devices", str(count), *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        yield proc, [proc.stdout.readline().strip() for _ in range(count)]
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait(timeout=10)
        proc.stdout.close()
        proc.stderr.close()


@pytest.fixture
def devices():
    with running(DEVICES, "--tcp", "127.0.0.1:0") as started:
        yield started


def test_devices_are_independent_and_stop_together(devices):
    proc, lines = devices
    assert all(line.startswith("tcp 127.0.0.1:") for line in lines), lines
    addresses = [line.split()[1] for line in lines]
    assert len(set(addresses)) == DEVICES  # a listener each

    hosts = [Host(a) for a in addresses]
    boots = [h.identify().boot_id for h in hosts]
    assert len(set(boots)) == DEVICES, boots  # each its own device
    for times in report_times(hosts, 20):
        assert_unbroken(times)

    # One host goes away: the others' devices stream on, not a report lost.
    hosts[1].close()
    for times in report_times([hosts[0], hosts[2]], 50):
        assert_unbroken(times)
    # ... and its own device kept running: a new host finds the same boot.
    hosts[1] = Host(addresses[1])
    assert hosts[1].identify().boot_id == boots[1]

    # SIGTERM: every device makes its local e-stop (its host hears it), then the process exits.
    proc.send_signal(signal.SIGTERM)
    estop = [False] * DEVICES
    deadline = time.monotonic() + DEADLINE_S
    while not all(h.closed_by_device for h in hosts):
        assert time.monotonic() < deadline, f"e-stop heard {estop}, closed {[h.closed_by_device for h in hosts]}"
        for i, host in enumerate(hosts):
            if not host.closed_by_device:
                estop[i] |= any(isinstance(m, FaultRaised) and m.fault_code == FaultCode.EMERGENCY_STOP
                                for m in host.read())
    assert estop == [True] * DEVICES
    assert proc.wait(timeout=DEADLINE_S) == 0
    said = proc.stderr.read()
    for k in range(1, DEVICES + 1):
        assert f"device {k}: stopped at" in said and "motors off" in said, said
    for host in hosts:
        host.close()


def test_faults_are_refused_with_several_devices(tmp_path):
    faults = tmp_path / "faults.json"
    faults.write_text('[{"type": "estop", "at_s": 1}]')
    done = subprocess.run([sim_binary(), "--tcp", "127.0.0.1:0", "--devices", "2", "--faults", str(faults)],
                          capture_output=True, text=True, timeout=30)
    assert done.returncode == 2
    assert "--faults with --devices 2" in done.stderr
    assert done.stdout == ""  # no device was started


def test_a_port_range_past_65535_is_refused_before_any_device_starts():
    done = subprocess.run([sim_binary(), "--tcp", "127.0.0.1:65535", "--devices", "2"],
                          capture_output=True, text=True, timeout=30)
    assert done.returncode == 1
    assert "device 2 would need port 65536" in done.stderr
    assert done.stdout == ""



def identify_over_pty(path: str) -> int:
    """The boot id a device answers an identify_request with on the pty at ``path``."""
    serial = pytest.importorskip("serial")
    port = serial.serial_for_url(path, baudrate=115200, timeout=0.05)
    try:
        decoder, nonce = FrameDecoder(), random.getrandbits(32)
        port.write(b"\x7e" + encode_message_frame(0, IdentifyRequest(session_nonce=nonce)))
        deadline = time.monotonic() + DEADLINE_S
        while time.monotonic() < deadline:
            for m in (decode_frame(f) for f in decoder.feed(port.read(4096))):
                if isinstance(m, IdentifyResponse) and m.session_nonce == nonce:
                    return m.boot_id
        raise AssertionError(f"no identify_response on {path}")
    finally:
        port.close()


def test_pty_devices_each_have_their_own_line():
    with running(2, "--pty", "--boot-id", "40") as (proc, lines):
        assert all(line.startswith("pty /dev/") for line in lines) and lines[0] != lines[1], lines
        assert [identify_over_pty(line.split(" ", 1)[1]) for line in lines] == [40, 41]
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=DEADLINE_S) == 0
