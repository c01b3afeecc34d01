"""rehap-sim, the real binary: batch mode through device/sim/run_batch.py, and
the real-time links (--pty, --tcp) as the gateway opens them."""

from __future__ import annotations

import json
import os
import signal
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "device" / "sim"))
import run_batch  # noqa: E402

PROTOCOL_HASH = json.loads((REPO / "device" / "vectors" / "protocol.json").read_text())["protocol"]["hash"]


def sim_binary() -> str:
    try:
        return run_batch.find_sim()
    except SystemExit:
        pytest.skip("rehap-sim is not built (make device)")


def crc16(data: bytes) -> int:
    crc = 0xFFFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0x8408 if crc & 1 else crc >> 1
    return crc


def frame(seq: int, payload: bytes) -> bytes:
    body = bytes([len(payload) + 5, seq]) + payload
    return body + struct.pack("<H", crc16(body)) + b"\x7e"


def identify_request(nonce: int = 0x1234) -> bytes:
    # The request carries a session nonce in newer protocol versions; the
    # protocol description says which (its field list).
    desc = json.loads((REPO / "device" / "vectors" / "protocol.json").read_text())["protocol"]["description"]
    line = next(l for l in desc.splitlines() if l.startswith("01 "))
    payload = b"\x01" + (struct.pack("<I", nonce) if "session_nonce" in line else b"")
    return b"\x7e" + frame(0, payload)


def read_frames(read, timeout_s: float = 2.0) -> list[bytes]:
    """Payloads of the good frames that arrive within timeout_s."""
    buf = b""
    out = []
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        buf += read()
        while buf:
            if buf[0] == 0x7E:
                buf = buf[1:]
                continue
            n = buf[0]
            if n < 5 or n > 120:
                buf = buf[1:]
                continue
            if len(buf) < n:
                break
            f, buf = buf[:n], buf[n:]
            if f[-1] == 0x7E and struct.unpack("<H", f[-3:-1])[0] == crc16(f[:-3]):
                out.append(f[2:-3])
        if any(p[0] == 0x82 for p in out):
            break
    return out


def identify_of(payloads: list[bytes]) -> tuple[int, int]:
    resp = next(p for p in payloads if p[0] == 0x82)
    return struct.unpack("<II", resp[1:9])  # protocol_hash, boot_id


@pytest.fixture
def sim():
    procs = []

    def start(*args: str) -> tuple[subprocess.Popen, str]:
        p = subprocess.Popen([sim_binary(), *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        procs.append(p)
        return p, p.stdout.readline().strip()

    yield start
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
            p.wait(timeout=5)


def test_batch_reports_tracking_figures_for_a_routine():
    scenario = json.loads((REPO / "device" / "sim" / "scenarios" / "paper_femur_ascending.json").read_text())
    scenario["routine"] = "a30\nd2\n"
    r = run_batch.run(scenario, sim=sim_binary())
    for link in ("a", "b"):
        for key in ("steady_state_error_deg", "rms_error_deg", "max_error_deg", "peak_speed_deg_s", "peak_output"):
            assert key in r[link]
    assert r["faults"] == []
    assert r["a"]["moves_evaluated"] == 1
    assert r["a"]["steady_state_error_deg"] < 0.2
    assert r["sim_time_s"] > 8.0
    assert r["speed_x_realtime"] > 20  # the suite's machine may be busy; the benchmark measures it


def test_batch_is_deterministic_for_a_seed(tmp_path):
    scenario = {"routine": "t8a20b30\nd1\n", "patient": {"height_m": 1.5, "weight_kg": 45}, "seed": 3,
                "faults": [{"type": "serial_noise", "at_s": 0.5, "rate": 0.005}]}
    a = run_batch.run(scenario, sim=sim_binary(), csv=str(tmp_path / "a.csv"))
    b = run_batch.run(scenario, sim=sim_binary(), csv=str(tmp_path / "b.csv"))
    for r in (a, b):
        r.pop("wall_time_s")
        r.pop("speed_x_realtime")
    assert a == b
    assert (tmp_path / "a.csv").read_text() == (tmp_path / "b.csv").read_text()
    assert (tmp_path / "a.csv").read_text().startswith("t_s,state,a_ref_deg")


def test_batch_safety_overrides_are_named_and_checked():
    # The paper's controller pushes 35 % against a 49 % knee load without
    # moving: the firmware's stall monitor stops it; widened, it runs on.
    base = {"routine": "b0\nd1\n", "start": {"femur_deg": 90, "tibia_deg": 90}, "controller": "paper",
            "patient": {"height_m": 1.5, "weight_kg": 45}}
    stopped = run_batch.run(base, sim=sim_binary())
    assert [f["name"] for f in stopped["faults"]] == ["stall"]
    widened = run_batch.run(base | {"safety": {"stall_time_ms": 60000, "stall_rest_time_ms": 60000}}, sim=sim_binary())
    assert "stall" not in [f["name"] for f in widened["faults"]]
    with pytest.raises(RuntimeError, match='unknown safety setting "stall_seconds"'):
        run_batch.run(base | {"safety": {"stall_seconds": 1}}, sim=sim_binary())
    with pytest.raises(RuntimeError, match="invalid SafetyConfig"):
        run_batch.run(base | {"safety": {"stall_time_ms": 2000, "stall_rest_time_ms": 1000}}, sim=sim_binary())


def test_pty_speaks_the_protocol(sim):
    serial = pytest.importorskip("serial")
    proc, line = sim("--pty", "--boot-id", "0xB007")
    assert line.startswith("pty /dev/")
    port = serial.serial_for_url(line.split(" ", 1)[1], baudrate=115200, timeout=0.05)
    port.write(identify_request())
    h, boot = identify_of(read_frames(lambda: port.read(4096)))
    assert h == PROTOCOL_HASH
    assert boot == 0xB007
    port.close()
    proc.send_signal(signal.SIGINT)
    assert proc.wait(timeout=5) == 0
    assert "motors off" in proc.stderr.read()


def test_tcp_reconnect_finds_the_same_running_device(sim):
    proc, line = sim("--tcp", "127.0.0.1:0", "--boot-id", "77")
    assert line.startswith("tcp 127.0.0.1:")
    port = int(line.rsplit(":", 1)[1])

    def session() -> tuple[int, int]:
        s = socket.create_connection(("127.0.0.1", port), timeout=2)
        s.settimeout(0.05)

        def read() -> bytes:
            try:
                return s.recv(4096)
            except socket.timeout:
                return b""

        s.sendall(identify_request())
        result = identify_of(read_frames(read))
        s.close()
        return result

    assert session() == (PROTOCOL_HASH, 77)
    time.sleep(0.2)
    assert session() == (PROTOCOL_HASH, 77)  # same boot: the device kept running
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=5) == 0


def test_tcp_binds_loopback_by_default(sim):
    proc, line = sim("--tcp", "0")
    assert line.startswith("tcp 127.0.0.1:")


def test_rehap_sim_subcommand_passes_its_arguments_through(tmp_path):
    # `rehap sim …` is rehap-sim itself: options it does not know are
    # rehap-sim's, and so are its output and exit status.
    rehap = Path(sys.executable).parent / "rehap"
    env = os.environ | {"REHAP_SIM": sim_binary()}
    shown = subprocess.run([str(rehap), "sim", "--help"], capture_output=True, text=True, env=env, timeout=30)
    assert "--batch SCENARIO.json" in shown.stdout + shown.stderr
    scenario = tmp_path / "s.json"
    scenario.write_text(json.dumps(run_batch.prepare({"routine": "a5\nd1\n"})))
    done = subprocess.run([str(rehap), "sim", "--batch", str(scenario)], capture_output=True, text=True, env=env, timeout=60)
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)["a"]["moves"] == 1
    bad = subprocess.run([str(rehap), "sim", "--no-such-flag"], capture_output=True, text=True, env=env, timeout=30)
    assert bad.returncode != 0 and "--no-such-flag" in bad.stderr
