"""`rehap gateway` and `rehap monitor`: the gateway package's subcommands.

Registered through the ``rehap.commands`` entry-point group (see
``rehap_routines.command_line``); ``python -m rehap_gateway.cli`` runs the
same two without the dispatcher. Both take the same Zenoh flags
(``zenoh_config.add_zenoh_arguments``); multicast scouting and gossip are
always off and endpoints default to loopback.

``rehap gateway`` owns one device's serial port and serves it on Zenoh until
SIGINT/SIGTERM. ``rehap monitor`` is a live text view for a remote observer:
state (throttled to ``--state-hz`` lines a second), every event, job
progress; joining mid-run it first prints the run so far from the gateway's
recording (backfill), gap-free by sequence number.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any, TextIO

from .api.keys import validate_device_id
from .api.zenoh_config import ZenohConfigError, add_zenoh_arguments, build_config, settings_from_args
from .connection import REPORT_RATE_HZ, REPORT_RATE_RANGE_HZ

__all__ = ["default_db_path", "main", "register", "register_gateway", "register_monitor"]


def default_db_path(device_id: str) -> Path:
    state_home = os.environ.get("XDG_STATE_HOME") or str(Path.home() / ".local" / "state")
    return Path(state_home) / "rehap" / f"gateway-{device_id}.sqlite3"


def _device_id(text: str) -> str:
    try:
        return validate_device_id(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from error


def _report_rate(text: str) -> int:
    low, high = REPORT_RATE_RANGE_HZ
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a whole number of reports per second: {text!r}") from None
    if not low <= value <= high:
        raise argparse.ArgumentTypeError(f"{value} Hz is outside {low}..{high} Hz")
    return value


def register(commands: Any) -> None:
    """Both subcommands (for ``python -m rehap_gateway.cli``)."""
    register_gateway(commands)
    register_monitor(commands)


def register_gateway(commands: Any) -> None:
    """The ``rehap.commands`` entry point ``gateway``."""
    gateway = commands.add_parser(
        "gateway", help="own a device's serial link and serve it on Zenoh",
        description="Own one device's serial port, run jobs, record every run and serve it all on Zenoh.",
    )
    gateway.add_argument("--serial", required=True, metavar="URL",
                         help="pyserial URL: /dev/serial/by-id/..., /dev/ttyACM0, a pty, socket://127.0.0.1:PORT")
    gateway.add_argument("--device-id", required=True, type=_device_id, metavar="ID", help="the key chunk: rehap/ID/...")
    gateway.add_argument("--db", metavar="PATH", help="the recording (SQLite); default $XDG_STATE_HOME/rehap/gateway-ID.sqlite3")
    gateway.add_argument("--keep-records", type=int, default=5_000_000, metavar="N", help="retention: newest N records (default 5e6)")
    gateway.add_argument("--keep-days", type=float, default=14.0, metavar="D", help="retention: at most D days (default 14)")
    gateway.add_argument("--report-hz", type=_report_rate, default=REPORT_RATE_HZ, metavar="HZ",
                         help=f"the device's state report rate, {REPORT_RATE_RANGE_HZ[0]}..{REPORT_RATE_RANGE_HZ[1]}"
                              f" (default {REPORT_RATE_HZ}; what rehap/ID/state carries)")
    add_zenoh_arguments(gateway, default_mode="router")
    gateway.set_defaults(run=run_gateway)


def register_monitor(commands: Any) -> None:
    """The ``rehap.commands`` entry point ``monitor``."""
    monitor = commands.add_parser(
        "monitor", help="live text view of a device's state, events and jobs",
        description="Watch a gateway over Zenoh: state, events and job progress; joins mid-run with backfill.",
    )
    monitor.add_argument("device_id", nargs="?", type=_device_id, metavar="DEVICE_ID",
                         help="the device to watch (default: the only one present)")
    monitor.add_argument("--state-hz", type=float, default=2.0, metavar="HZ", help="state lines per second (default 2; 0 = none)")
    monitor.add_argument("--since", type=int, default=None, metavar="SEQ", help="backfill every record after SEQ")
    monitor.add_argument("--no-backfill", action="store_true", help="live only (default: backfill the current job from its start)")
    monitor.add_argument("--json", action="store_true", help="one JSON line per record, every state included")
    monitor.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S seconds")
    monitor.add_argument("--wait", type=float, default=10.0, metavar="S", help="wait up to S seconds for the Zenoh router (default 10)")
    add_zenoh_arguments(monitor, default_mode="client")
    monitor.set_defaults(run=run_monitor)


# --------------------------------------------------------------------------
# rehap gateway


def run_gateway(args: argparse.Namespace) -> int:
    try:
        settings = settings_from_args(args)
        build_config(settings)  # refuse a bad config before touching the serial port
    except ZenohConfigError as error:
        print(f"rehap gateway: {error}", file=sys.stderr)
        return 2
    try:
        return asyncio.run(_gateway(args, settings))
    except KeyboardInterrupt:
        return 130


async def _gateway(args: argparse.Namespace, settings: Any) -> int:
    from .api.server import serve
    from .heap import freeze_startup_heap
    from .recording import Recorder, RecordingError, Retention

    try:
        from .service import GatewayService
    except ImportError as error:  # the device side is a separate module
        print(f"rehap gateway: the device service is not available: {error}", file=sys.stderr)
        return 1
    db_path = Path(args.db) if args.db else default_db_path(args.device_id)
    try:
        recorder = Recorder(db_path, device_id=args.device_id,
                            retention=Retention(max_records=args.keep_records, max_age_s=args.keep_days * 86400.0))
    except RecordingError as error:
        print(f"rehap gateway: {error}", file=sys.stderr)
        return 2
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    service = _make_service(GatewayService, args)
    try:
        await _maybe_await(getattr(service, "start", None))
        async with serve(service, args.device_id, settings=settings, recorder=recorder):
            print(f"rehap gateway: serving {args.serial} as rehap/{args.device_id}/** "
                  f"(recording {db_path}, seq {recorder.last_seq})", file=sys.stderr)
            freeze_startup_heap()
            await stop.wait()
    finally:
        for name in ("stop", "close"):
            if hasattr(service, name):
                await _maybe_await(getattr(service, name))
                break
        recorder.close()
    return 0


def _make_service(cls: Any, args: argparse.Namespace) -> Any:
    return cls(args.serial, device_id=args.device_id, report_rate_hz=args.report_hz)


async def _maybe_await(fn: Any) -> None:
    if fn is None:
        return
    result = fn()
    if asyncio.iscoroutine(result) or isinstance(result, asyncio.Future):
        await result


# --------------------------------------------------------------------------
# rehap monitor


def run_monitor(args: argparse.Namespace) -> int:
    from .api.client import GatewayClient, list_devices, open_session

    try:
        session = open_session(settings_from_args(args), connect_timeout_s=args.wait)
    except (ZenohConfigError, ConnectionError) as error:
        print(f"rehap monitor: {error}", file=sys.stderr)
        return 2
    out = sys.stdout
    try:
        device_id = args.device_id
        if device_id is None:
            present = list_devices(session, timeout_s=2.0)
            if len(present) != 1:
                if present:
                    print("several devices are present; name one:\n  " + "\n  ".join(present), file=sys.stderr)
                else:
                    print("rehap monitor: no gateway is present (is `rehap gateway` running, and do the "
                          "--connect endpoints reach it?)", file=sys.stderr)
                return 2
            device_id = present[0]
        client = GatewayClient(session, device_id)
        view = MonitorView(out, device_id, json_lines=args.json, state_hz=args.state_hz)
        if not args.json:
            present_now = client.present(timeout_s=2.0)
            print(f"monitoring {device_id}" + ("" if present_now else " (no gateway present yet: waiting)"), file=out)
        follower = client.follow(
            view.show,
            after_seq=args.since,
            from_job_start=not args.no_backfill and args.since is None,
            on_gap=view.gap,
            first_message_timeout_s=3600.0,
        )
        deadline = None if args.duration is None else time.monotonic() + args.duration
        stopped = threading.Event()
        try:
            while not stopped.wait(0.1):
                if deadline is not None and time.monotonic() >= deadline:
                    break
        except KeyboardInterrupt:
            pass
        follower.close()
        client.close()
        if not args.json:
            print(f"-- {follower.delivered} records ({follower.backfilled} backfilled, "
                  f"{follower.refilled} refilled, {len(follower.gaps)} gaps)", file=out)
        out.flush()
        return 0
    finally:
        session.close()


class MonitorView:
    """Formats records for people (or as JSON lines)."""

    def __init__(self, out: TextIO, device_id: str, *, json_lines: bool, state_hz: float) -> None:
        self.out = out
        self.device_id = device_id
        self.json_lines = json_lines
        self.state_period_s = 1.0 / state_hz if state_hz > 0 else None
        self._last_state_s = 0.0
        self._backfilled_states = 0
        self._last_job: Any = None
        self._position_valid: bool | None = None
        self._lock = threading.Lock()

    def _print(self, line: str) -> None:
        with self._lock:
            print(line, file=self.out, flush=True)

    def gap(self, first: int, last: int) -> None:
        if self.json_lines:
            self._print('{"gap": [%d, %d]}' % (first, last))
        else:
            self._print(f"!! records {first}..{last} are no longer recorded (retention); they are missing here")

    def show(self, record: Any, live: bool) -> None:
        if self.json_lines:
            self._print(record.model_dump_json()[:-1] + f',"live":{"true" if live else "false"}}}')
            return
        tag = "" if live else "(backfill) "
        if record.topic == "state":
            if not live:
                self._backfilled_states += 1
                return
            if self._backfilled_states:
                self._print(f"   ... {self._backfilled_states} earlier state reports backfilled")
                self._backfilled_states = 0
            valid = record.position_valid
            if valid is not None and valid != self._position_valid:
                if not valid or self._position_valid is not None:  # said at once, not at the next state line
                    self._print(f"[{record.seq}] " + ("position valid again" if valid else
                                "POSITION UNKNOWN: no job can start until set_position confirms the leg's pose"))
                self._position_valid = valid
            now = time.monotonic()
            if self.state_period_s is None or now - self._last_state_s < self.state_period_s:
                return
            self._last_state_s = now
            self._print(format_state(record, self._last_job))
        elif record.topic == "job":
            changed = self._last_job is None or self._last_job.state != record.state
            self._last_job = record
            if changed:
                self._print(f"{tag}[{record.seq}] job {record.job_id} {record.state} "
                            f"{record.progress * 100:5.1f} %" + (f" ({record.reason})" if record.reason else ""))
        else:
            self._print(f"{tag}[{record.seq}] {format_event(record)}")


def format_state(state: Any, job: Any = None) -> str:
    f, t = state.femur, state.tibia
    fault = f" FAULT {state.fault.name}" if state.fault else ""
    if state.position_valid is False:
        fault += " POSITION UNKNOWN (set_position)"
    line = (f"[{state.seq}] {state.state:<7}{fault} femur {f.position_deg:7.2f} (ref {f.reference_deg:7.2f}) deg "
            f"tibia {t.position_deg:7.2f} (ref {t.reference_deg:7.2f}) deg  credits {state.queue_credits} "
            f"seg {state.segment_id}")
    if job is not None and job.state not in ("completed", "cancelled", "failed", "interrupted"):
        line += f"  | job {job.job_id} {job.state} {job.progress * 100:5.1f} % {job.remaining_s:6.1f} s left"
    return line


def format_event(event: Any) -> str:
    kind = event.kind
    if kind == "fault":
        return f"FAULT {event.fault.name}: {event.fault.summary}"
    if kind == "state_change":
        return f"device {event.previous} -> {event.current}"
    if kind == "job_transition":
        return f"job {event.job_id} {event.previous} -> {event.current}" + (f" ({event.reason})" if event.reason else "")
    if kind == "command":
        who = f" by {event.issued_by}" if event.issued_by else ""
        return f"command {event.command}{who}: {event.status}" + (f" ({event.reason})" if event.reason else "")
    if kind == "resistance":
        links = "+".join(n for n, on in (("femur", event.femur), ("tibia", event.tibia)) if on)
        return f"resistance on {links} at femur {event.femur_deg:.1f} tibia {event.tibia_deg:.1f} deg"
    if kind == "connection":
        return (f"link {event.status}" + (f" (boot {event.boot_id:#x})" if event.boot_id is not None else "")
                + (" position unknown: set_position needed" if event.position_valid is False else ""))
    if kind == "position_set":
        return (f"position set: femur {event.femur_deg:.2f} deg (was {event.femur_was_deg:.2f}), "
                f"tibia {event.tibia_deg:.2f} deg (was {event.tibia_was_deg:.2f})")
    return f"{kind}: {event.message}" if event.message else kind


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="rehap")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    register(commands)
    args = parser.parse_args(argv)
    return int(args.run(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
