"""The connection against the real rehap-sim, over a pty and over TCP:
identify and the protocol check; the simulator killed mid-run -> the job is
interrupted within 1 s, the gateway reconnects when it comes back, and
nothing moves by itself; the gateway killed with SIGKILL mid-run -> the
device holds within 300 ms and cuts the motors at 1 s (device/FAULTS.md,
host_silence), seen by a second, passive connection that never writes."""

from __future__ import annotations

import asyncio
import os
import signal
import subprocess
import sys
import textwrap
import time

from conftest import REPO, gateway, progress_of, run_async, start_job, start_running, until

from rehap_gateway.api import models as api
from rehap_gateway.link import open_port
from rehap_gateway.service import GatewayService
from rehap_gateway.protocol import PROTOCOL_HASH, DeviceState, FrameDecoder, StateReport, decode_frame

MEASURED: dict[str, float] = {}  # figures for the report (printed with -s)


def test_identify_checks_the_protocol_and_remembers_the_boot(sim):
    async def main():
        async with gateway(sim.url) as service:
            identity = service.connection.identity
            assert identity.protocol_hash == PROTOCOL_HASH
            assert identity.queue_capacity > 1
            snapshot = service.snapshot()
            assert snapshot["connection"]["state"] == "connected"
            assert snapshot["device"]["state"] == "locked"
            assert snapshot["connection"]["identity"]["position_valid"] is True  # a power-on boot
            assert snapshot["device"]["position_valid"] is True
            assert any(isinstance(m, api.ConnectionEvent) and m.status == "connected" for m in service.seen)

    run_async(main(), 10)


def test_the_gateway_sets_the_report_rate_it_was_given_and_refuses_one_outside_50_to_100_hz(sim):
    async def main():
        async with gateway(sim.url, report_rate_hz=50) as service:
            await asyncio.sleep(0.3)  # the rate change is a command: let it land
            stamps = []
            service.control.on_report(lambda report: stamps.append(report.device_time_us))
            await asyncio.sleep(1.0)
            periods = {round((b - a) / 1000) for a, b in zip(stamps, stamps[1:])}
            assert periods == {20}, periods  # every 20 ms of device time: 50 Hz
            # and a routine runs to its end at that rate (credits, progress)
            reply = await service.command(start_job(controller="paper"))
            assert reply.accepted, reply
            job = service.runner.job
            await service.runner.wait_final(job, 10)
            assert job.state.value == "completed" and progress_of(service, job.job_id)[-1] == 1.0
        for bad in (49, 101, 0):
            try:
                GatewayService(sim.url, report_rate_hz=bad)
            except ValueError as error:
                assert "outside 50..100 Hz" in str(error)
            else:
                raise AssertionError(f"{bad} Hz accepted")

    run_async(main(), 20)


def test_sim_killed_mid_run_interrupts_the_job_and_reconnect_does_not_restart_motion(sim):
    async def main():
        async with gateway(sim.url) as service:
            job = await start_running(service)
            first_boot = service.connection.identity.boot_id
            killed = time.monotonic()
            sim.kill()
            await until(lambda: job.state.value == "interrupted", 1.0)
            interrupted_ms = (time.monotonic() - killed) * 1000
            assert "link lost" in job.reason
            refused = await service.command(api.Hold())
            assert refused.refusal == "no_job"
            estop = await service.command(api.Estop())
            assert estop.refusal == "not_connected"
            await asyncio.sleep(0.3)
            back = time.monotonic()
            sim.start()
            await service.connection.wait_connected(5)
            reconnect_ms = (time.monotonic() - back) * 1000
            assert service.connection.identity.boot_id != first_boot
            assert any(isinstance(m, api.ConnectionEvent) and m.status == "device_reset" for m in service.seen)
            # nothing moves by itself: LOCKED, and it stays so
            states = set()
            deadline = time.monotonic() + 0.6
            while time.monotonic() < deadline:
                report = await service.control.next_report(1)
                states.add(DeviceState(report.state))
            assert states == {DeviceState.LOCKED}
            assert job.state.value == "interrupted"
            assert not service.runner.active
            MEASURED[f"interrupted_ms_{sim.transport}"] = interrupted_ms
            MEASURED[f"reconnect_ms_{sim.transport}"] = reconnect_ms
            print(f"\n[{sim.transport}] interrupted {interrupted_ms:.0f} ms after kill; reconnected {reconnect_ms:.0f} ms after restart")

    run_async(main(), 20)


def test_a_reconnect_to_the_same_device_cancels_what_the_interrupted_job_left(sim):
    """The link drops but the device lives (a USB hiccup): the identify
    holds the job, the job is interrupted, and on reconnect the gateway
    cancels the leftover queue, so a later resume cannot start it again."""

    async def main():
        async with gateway(sim.url) as service:
            job = await start_running(service)
            boot = service.connection.identity.boot_id
            service.connection.drop_session("test: cable wiggle")
            assert job.state.value == "interrupted"
            await service.connection.wait_connected(5)
            assert service.connection.identity.boot_id == boot
            await until(lambda: service.control.report is not None and service.control.report.state == DeviceState.IDLE, 3)
            resume = await service.command(api.Resume())
            assert resume.refusal == "no_job"
            report = await service.control.next_report(1)
            assert report.state == DeviceState.IDLE

    run_async(main(), 20)


GATEWAY_CHILD = textwrap.dedent("""
    import asyncio, sys
    sys.path.insert(0, {tests!r})
    from conftest import gateway, start_running

    async def main():
        async with gateway({url!r}) as service:
            await start_running(service, timeout_s=10)
            print("running", flush=True)
            await asyncio.sleep(60)

    asyncio.run(main())
""")


def test_gateway_killed_mid_run_device_holds_within_300_ms_then_cuts_the_motors(sim):
    child = subprocess.Popen([sys.executable, "-c", GATEWAY_CHILD.format(tests=str(REPO / "tests/gateway"), url=sim.url)],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = child.stdout.readline()
        assert line.strip() == "running", child.stderr.read() if child.poll() is not None else line
        child.send_signal(signal.SIGKILL)
        killed = time.monotonic()
        child.wait(5)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
    # A second connection that only listens: it never writes, so the
    # device hears no host at all.
    port = None
    deadline = time.monotonic() + 2
    while port is None:
        try:
            port = open_port(sim.url)
        except Exception:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.01)
    decoder = FrameDecoder()
    seen: list[tuple[float, StateReport]] = []
    try:
        while time.monotonic() - killed < 2.0:
            data = port.read(4096)
            now = time.monotonic()
            for frame in decoder.feed(data):
                try:
                    message = decode_frame(frame)
                except Exception:
                    continue
                if isinstance(message, StateReport):
                    seen.append((now, message))
            if seen and seen[-1][1].state == DeviceState.FAULT:
                break
            if not data:
                time.sleep(0.002)
    finally:
        port.close()
    assert seen, "the passive connection heard reports"
    # Time each report by the device's own clock, mapped onto ours with the
    # least-delayed report: what the device did when, not when a busy
    # machine let this reader see it.
    offset = min(t - r.device_time_us / 1e6 for t, r in seen)
    states = [(r.device_time_us / 1e6 + offset - killed, DeviceState(r.state), r) for _, r in seen]
    held = next(t for t, s, _ in states if s == DeviceState.HELD)
    fault = next((t, r) for t, s, r in states if s == DeviceState.FAULT)
    assert all(s in (DeviceState.RUNNING, DeviceState.HELD) for t, s, _ in states if t < held + 0.001)
    assert held <= 0.300 + 0.02, f"held {held * 1000:.0f} ms after the kill"
    assert fault[1].fault_code == 11, "host_silence"
    assert fault[1].femur_output_duty == 0.0 and fault[1].tibia_output_duty == 0.0
    assert 0.7 <= fault[0] <= 1.1 + 0.05, f"motors off {fault[0] * 1000:.0f} ms after the kill"
    MEASURED[f"hold_after_gateway_kill_ms_{sim.transport}"] = held * 1000
    print(f"\n[{sim.transport}] device held {held * 1000:.0f} ms after the gateway's SIGKILL; motors off (host_silence) at {fault[0] * 1000:.0f} ms")


def test_pyserial_never_opens_1200_baud():
    import pytest

    from rehap_gateway.link import LinkError

    with pytest.raises(LinkError, match="1200"):
        open_port("/dev/null", baudrate=1200)
    assert os.path.exists("/dev/null")


def test_a_device_that_falls_silent_interrupts_the_job_and_its_leftovers_are_cancelled(sim):
    """The port stays open but nothing comes (a stalled USB device; here the
    simulator stopped with SIGSTOP): interrupted after 300 ms of silence;
    when it speaks again the gateway reconnects to the same boot and
    cancels what the job left queued."""

    async def main():
        async with gateway(sim.url) as service:
            job = await start_running(service)
            boot = service.connection.identity.boot_id
            stopped = time.monotonic()
            sim.proc.send_signal(signal.SIGSTOP)
            try:
                await until(lambda: job.state.value == "interrupted", 1.0)
                silent_ms = (time.monotonic() - stopped) * 1000
                assert "silent" in job.reason
            finally:
                sim.proc.send_signal(signal.SIGCONT)
            await service.connection.wait_connected(5)
            assert service.connection.identity.boot_id == boot
            await until(lambda: service.control.report is not None and service.control.report.state == DeviceState.IDLE, 3)
            assert not service.runner.active
            MEASURED[f"silent_interrupt_ms_{sim.transport}"] = silent_ms
            print(f"\n[{sim.transport}] silent device: job interrupted {silent_ms:.0f} ms after it stopped talking")

    run_async(main(), 20)


def test_a_gateway_stall_lets_the_device_hold_and_the_job_says_why(sim):
    """The gateway's own loop blocked for 450 ms: the device holds (host
    silence, 300 ms); the job is held, named as such, and resumes only
    when asked."""

    async def main():
        async with gateway(sim.url) as service:
            job = await start_running(service)
            time.sleep(0.45)  # blocks the event loop: no heartbeats go out
            await until(lambda: job.state.value == "held", 1)
            assert "gateway fell silent" in job.reason
            assert service.connection.host_stalls >= 1
            await asyncio.sleep(0.6)  # the hold settles; nothing resumes by itself
            assert job.state.value == "held"
            assert (await service.command(api.Resume())).accepted
            await until(lambda: job.state.value == "running", 1)
            assert (await service.command(api.Cancel())).accepted
            await service.runner.wait_final(job, 3)

    run_async(main(), 20)


def test_a_report_gate_that_raises_sends_every_report_to_the_loop(sim):
    """A bug in an off-loop gate must not lose reports: they go the safe way."""

    async def main():
        async with gateway(sim.url) as service:
            on_loop: list[int] = []

            def broken_gate(report):
                raise RuntimeError("a bug in a gate")

            service.control.on_report(lambda r: on_loop.append(r.device_time_us), off_loop_gate=broken_gate)
            await asyncio.sleep(0.5)
            assert len(on_loop) >= 30, f"{len(on_loop)} reports reached the loop in 0.5 s"
            assert on_loop == sorted(set(on_loop))
            states = [m.device_time_us for m in service.seen if m.topic == "state"]
            assert set(on_loop) <= set(states), "and each was published"

    run_async(main(), 20)


def test_plain_reports_skip_the_event_loop_and_everything_else_still_reaches_it(sim):
    """The link's reader thread takes a plain state report itself (the
    service's State is emitted there, in order, every report), so the loop
    does not wake for it; a command still sees the reports it waits for; a
    running job gets one at every change and at least one per progress
    period on the loop, and its progress is still published at ~10 Hz."""

    async def main():
        async with gateway(sim.url) as service:
            link = service.connection.link
            loop_thread = __import__("threading").get_ident()
            threads: set[int] = set()
            service.control.on_report(lambda r: threads.add(-1),
                                      off_loop=lambda r: threads.add(__import__("threading").get_ident()))
            taken = link.off_loop_messages
            await asyncio.sleep(0.5)
            assert link.off_loop_messages - taken >= 30, "idle reports are taken on the reader thread"
            assert threads and loop_thread not in threads
            states = [m for m in service.seen if m.topic == "state"]
            times = [s.device_time_us for s in states]
            assert times == sorted(times) and len(set(times)) == len(times), "every report once, in order"
            # a command waits for reports: they come to the loop
            assert (await service.command(api.Hold())).refusal == "no_job"
            report = await service.control.next_report(1)
            assert report is not None
            job = await start_running(service, executed_ms=200)
            link = service.connection.link
            delivered, taken = link._delivered, link.off_loop_messages
            published = len(progress_of(service, job.job_id))
            await asyncio.sleep(0.5)
            to_loop, off_loop = link._delivered - delivered, link.off_loop_messages - taken
            assert job.state.value == "running"
            assert off_loop >= 25, f"a running job's unchanged reports skip the loop too ({off_loop} did)"
            assert 4 <= to_loop <= 25, f"one per progress period and at every change: {to_loop} in 0.5 s"
            assert len(progress_of(service, job.job_id)) - published >= 4, "progress at ~10 Hz"
            states = [m for m in service.seen if m.topic == "state"]
            assert [s.device_time_us for s in states] == sorted({s.device_time_us for s in states}), \
                "every report once, in order, while a job runs too"
            assert (await service.command(api.Cancel())).accepted
            await service.runner.wait_final(job, 3)

    run_async(main(), 20)
