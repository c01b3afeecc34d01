"""Fixtures for the gateway tests: the real ``rehap-sim``, over a pty and over
TCP on a free 127.0.0.1 port, started, killed, restarted and stopped.

The binary is ``$REHAP_SIM`` if set, else the first of ``build/device/rehap-sim``
(what ``make test`` builds), ``/tmp/build-gw/rehap-sim``, ``/tmp/build-sim/rehap-sim``.
Tests that need it are skipped, saying so, when none exists.

A pty's path changes every time the simulator starts, as a USB device's
``/dev/ttyACM*`` can; the fixture gives the gateway a stable symlink to it,
as ``/dev/serial/by-id/`` does, so a restarted simulator is found again.
"""

from __future__ import annotations

import asyncio
import os
import pathlib
import select
import signal
import socket
import subprocess
import time

import pytest

REPO = pathlib.Path(__file__).resolve().parents[2]
SIM_CANDIDATES = [REPO / "build/device/rehap-sim", pathlib.Path("/tmp/build-gw/rehap-sim"), pathlib.Path("/tmp/build-sim/rehap-sim")]


def find_sim() -> pathlib.Path | None:
    env = os.environ.get("REHAP_SIM")
    if env:
        return pathlib.Path(env)
    for candidate in SIM_CANDIDATES:
        if candidate.is_file() and os.access(candidate, os.X_OK):
            return candidate
    return None


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Sim:
    """One simulator: ``url`` stays the same across :meth:`restart`."""

    def __init__(self, binary: pathlib.Path, transport: str, workdir: pathlib.Path, extra: list[str]) -> None:
        self.binary = binary
        self.transport = transport
        self.workdir = workdir
        self.extra = list(extra)
        self.proc: subprocess.Popen | None = None
        self.port = free_port() if transport == "tcp" else None
        self.link_path = workdir / "rehap-sim-port"  # the by-id style stable name of the pty
        self.url = f"socket://127.0.0.1:{self.port}" if transport == "tcp" else str(self.link_path)
        self.starts = 0

    def start(self, timeout_s: float = 5.0) -> "Sim":
        args = [str(self.binary)]
        args += ["--tcp", f"127.0.0.1:{self.port}"] if self.transport == "tcp" else ["--pty"]
        args += self.extra
        self.starts += 1
        stderr = open(self.workdir / f"sim-{self.starts}.stderr", "wb")
        self.proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=stderr, stdin=subprocess.DEVNULL)
        stderr.close()
        ready, _, _ = select.select([self.proc.stdout], [], [], timeout_s)
        if not ready:
            self.kill()
            raise RuntimeError(f"rehap-sim printed no address within {timeout_s} s")
        line = self.proc.stdout.readline().decode().split()
        if len(line) != 2:
            self.kill()
            raise RuntimeError(f"rehap-sim said {line!r}")
        if self.transport == "pty":
            tmp = self.link_path.with_suffix(".tmp")
            tmp.unlink(missing_ok=True)
            tmp.symlink_to(line[1])
            tmp.replace(self.link_path)
        return self

    def kill(self) -> None:
        """SIGKILL: the process is gone at once, as a pulled cable."""
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGKILL)
            self.proc.wait(5)

    def restart(self) -> "Sim":
        self.kill()
        return self.start()

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(3)
            except subprocess.TimeoutExpired:
                self.kill()
        if self.proc is not None and self.proc.stdout:
            self.proc.stdout.close()

    def stderr_text(self) -> str:
        return "".join(p.read_text(errors="replace") for p in sorted(self.workdir.glob("sim-*.stderr")))


@pytest.fixture(scope="session")
def sim_binary() -> pathlib.Path:
    binary = find_sim()
    if binary is None:
        pytest.skip("rehap-sim is not built (make device, or set REHAP_SIM): the gateway's device tests need it")
    return binary


@pytest.fixture(params=["pty", "tcp"])
def transport(request) -> str:
    return request.param


@pytest.fixture
def make_sim(sim_binary, tmp_path):
    """``make_sim(transport, *extra_args)`` -> a started :class:`Sim`; all stopped after the test."""
    sims: list[Sim] = []

    def make(transport: str, *extra: str) -> Sim:
        workdir = tmp_path / f"sim{len(sims)}"
        workdir.mkdir()
        sim = Sim(sim_binary, transport, workdir, list(extra))
        sims.append(sim)
        return sim.start()

    yield make
    for sim in sims:
        sim.stop()


@pytest.fixture
def sim(make_sim, transport) -> Sim:
    return make_sim(transport)


def run_async(coro, timeout_s: float = 30.0):
    """Runs one test coroutine with a hard bound (no plugin needed)."""

    async def bounded():
        async with asyncio.timeout(timeout_s):
            return await coro

    return asyncio.run(bounded())


def wait_until(predicate, timeout_s: float, interval_s: float = 0.005):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(interval_s)
    return predicate()
