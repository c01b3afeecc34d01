"""Fixtures for the gateway tests: the real ``rehap-sim``, over a pty and over
TCP on a free 127.0.0.1 port, started, killed, restarted and stopped.

The binary is ``$REHAP_SIM`` if set, else the first of ``build/device/rehap-sim``
(what ``make test`` builds), ``/tmp/build-gw/rehap-sim``, ``/tmp/build-sim/rehap-sim``.
Tests that need it are skipped, saying so, when none exists.

The helpers at the bottom are what every sim test of the device service
shares: :func:`gateway` (a connected ``GatewayService`` that keeps every
message it emits in ``service.seen``), :func:`start_job` (the command),
:func:`start_running` (start a job and wait until it has moved), and
:func:`until`.

A pty's path changes every time the simulator starts, as a USB device's
``/dev/ttyACM*`` can; the fixture gives the gateway a stable symlink to it,
as ``/dev/serial/by-id/`` does, so a restarted simulator is found again.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import pathlib
import select
import signal
import socket
import subprocess
import time

import pytest

from rehap_gateway.api import models as api
from rehap_gateway.service import GatewayService
from rehap_routines import Limits, LinkLimits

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


# ---------------------------------------------------------------- the device service against the sim

LIMITS = Limits(femur=LinkLimits(min_deg=-5, max_deg=60, max_speed_deg_s=20),
                tibia=LinkLimits(min_deg=-10, max_deg=90, max_speed_deg_s=20))
# Small, slow moves and waits: short, and well inside what the simulated
# plant follows with the paper's controller.
ROUTINE = "t0.6a1b1\nd0.2\nt0.6a0.5b0.5\n"
LONG_ROUTINE = "t1a1b1\nd3\nt1a0.5b0.5\nd3\n"
#: the controller the sim tests use unless they say otherwise
DEFAULT_CONTROLLER = "paper"


def start_job(routine: str = ROUTINE, *, controller: str = DEFAULT_CONTROLLER, **fields) -> api.StartJob:
    """The start_job command for ``routine`` within :data:`LIMITS`, resistance detection off."""
    fields.setdefault("resistance_sensitivity", 0.0)
    return api.StartJob(routine=routine, limits=LIMITS, controller=controller, **fields)


@contextlib.asynccontextmanager
async def gateway(url: str, **options):
    """A started ``GatewayService`` on ``url``, connected and with a first
    report; ``service.seen`` is every message it emitted. Stopped after."""
    service = GatewayService(url, device_id="sim", **options)
    seen: list = []
    service.subscribe(seen.append)
    service.seen = seen  # type: ignore[attr-defined]
    await service.start()
    try:
        await service.connection.wait_connected(5)
        await service.control.next_report(2)
        yield service
    finally:
        await service.stop()


async def until(predicate, timeout_s: float, what: str = "condition"):
    """Waits for ``predicate()``; TimeoutError after ``timeout_s``."""
    async with asyncio.timeout(timeout_s):
        while not predicate():
            await asyncio.sleep(0.005)


async def start_running(service, routine: str = LONG_ROUTINE, *, executed_ms: int | None = 300,
                        timeout_s: float = 3.0, **fields):
    """Starts a job (the command must be accepted) and returns it once it is
    running and, unless ``executed_ms`` is None, has executed more than that
    much device time."""
    reply = await service.command(start_job(routine, **fields))
    assert reply.accepted, reply
    job = service.runner.job
    await until(lambda: job.state.value == "running" and (executed_ms is None or job.executed_ms > executed_ms), timeout_s)
    return job


def states_in(seen) -> list[api.State]:
    """The ``State`` models of the device reports among a service's emitted messages."""
    return [m.model() for m in seen if m.topic == "state"]


def progress_of(service, job_id):
    return [m.progress for m in service.seen if isinstance(m, api.JobProgress) and m.job_id == job_id]


def transitions_of(service, job_id):
    return [m.current for m in service.seen if isinstance(m, api.JobTransitionEvent) and m.job_id == job_id]
