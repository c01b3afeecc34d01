"""`rehap up`: the simulator, the gateway and the webapp together, on loopback (`make run`).

1. the webapp's database is migrated and, on the first start, an ``admin``
   is created whose generated password is printed once (only its hash is kept);
2. ``rehap-sim --tcp 127.0.0.1:0`` starts and says ``tcp 127.0.0.1:PORT``;
3. ``rehap gateway`` serves it as device ``sim1`` (a Zenoh router on
   ``tcp/127.0.0.1:7447``, recording in the data directory);
4. ``rehap web`` connects to that router and serves HTTP on 127.0.0.1;
5. the console URL is printed; Ctrl-C (or SIGTERM) stops the three in
   reverse order, and any of them stopping stops the rest.

This process never opens a Zenoh session: the children do, so nothing
forks after ``zenoh.open``. Each child runs in its own process group, so
Ctrl-C reaches only this process, which then stops them in order.
"""

from __future__ import annotations

import argparse
import ctypes
import os
import select
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import IO, Any

from rehap_gateway.api.keys import validate_device_id

__all__ = ["register_up"]

_REHAP = [sys.executable, "-m", "rehap_routines.command_line"]


def register_up(commands: Any) -> None:
    up = commands.add_parser("up", help="start the simulator, the gateway and the webapp (make run)",
                             description="Start rehap-sim, the gateway and the webapp on loopback and print the console URL.")
    up.add_argument("--data-dir", metavar="DIR", help="databases and logs (default $REHAP_STATE_DIR or ./var)")
    up.add_argument("--port", type=int, default=8080, help="the console's HTTP port (default 8080; 0 = any free port)")
    up.add_argument("--zenoh-port", type=int, default=7447, help="the gateway's Zenoh router port (default 7447)")
    up.add_argument("--device-id", default="sim1", help="the simulated device's id (default sim1)")
    up.add_argument("--sim", metavar="PATH", help="the rehap-sim binary (default $REHAP_SIM, .venv/bin/rehap-sim, "
                                                  "build/device/rehap-sim)")
    up.set_defaults(run=run_up)


def _find_sim(given: str | None) -> Path | None:
    candidates = [given, os.environ.get("REHAP_SIM"), str(Path(sys.executable).parent / "rehap-sim"),
                  "build/device/rehap-sim", shutil.which("rehap-sim")]
    for candidate in candidates:
        if candidate and Path(candidate).is_file() and os.access(candidate, os.X_OK):
            return Path(candidate)
    return None


def _die_with_parent() -> None:
    """In the child, before exec: SIGTERM when `rehap up` dies, however it
    dies (SIGKILL included). Each child has its own session so that a
    terminal's Ctrl-C reaches only `rehap up`, which stops them in order;
    without this a killed `rehap up` would leave them running for good."""
    if sys.platform.startswith("linux"):
        libc = ctypes.CDLL(None, use_errno=True)
        PR_SET_PDEATHSIG = 1
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
        if os.getppid() == 1:  # the parent died before prctl took effect
            os._exit(1)


class _Child:
    def __init__(self, name: str, argv: list[str], log: Path) -> None:
        self.name = name
        self.log = log
        self._log_file = open(log, "ab")
        self.proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=self._log_file, stdin=subprocess.DEVNULL,
                                     start_new_session=True, preexec_fn=_die_with_parent)

    def first_line(self, timeout_s: float) -> str | None:
        """The first line the child prints; the rest of its output goes to its log."""
        stdout: IO[bytes] = self.proc.stdout  # type: ignore[assignment]
        ready, _, _ = select.select([stdout], [], [], timeout_s)
        line = stdout.readline().decode(errors="replace").strip() if ready else None
        threading.Thread(target=self._drain, daemon=True).start()
        return line or None

    def _drain(self) -> None:
        for chunk in iter(lambda: self.proc.stdout.read1(4096), b""):  # type: ignore[union-attr]
            self._log_file.write(chunk)
            self._log_file.flush()

    def stop(self, timeout_s: float = 10.0) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        self._log_file.close()


def run_up(args: argparse.Namespace) -> int:
    from .auth import create_first_admin
    from .db.engine import Database

    try:
        validate_device_id(args.device_id)
    except ValueError as error:
        print(f"rehap up: {error}", file=sys.stderr)
        return 2
    data_dir = Path(args.data_dir or os.environ.get("REHAP_STATE_DIR") or "var").resolve()
    data_dir.mkdir(parents=True, exist_ok=True)
    sim = _find_sim(args.sim)
    if sim is None:
        print("rehap up: no rehap-sim binary (build it with `make sim`, or pass --sim PATH)", file=sys.stderr)
        return 2
    db_url = f"sqlite:///{data_dir / 'webapp.sqlite3'}"
    db = Database(db_url)
    db.migrate()
    with db.sessions() as session:
        password = create_first_admin(session)
    db.close()
    if password:
        print(f"First start: created the webapp user 'admin' with the password\n\n    {password}\n\n"
              "It is shown only this once; add more users with `.venv/bin/rehap users add NAME --role ROLE`.\n",
              flush=True)

    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    children: list[_Child] = []
    try:
        sim_child = _Child("rehap-sim", [str(sim), "--tcp", "127.0.0.1:0"], data_dir / "sim.log")
        children.append(sim_child)
        said = (sim_child.first_line(10.0) or "").split()
        if len(said) != 2 or said[0] != "tcp":
            print(f"rehap up: rehap-sim did not start (said {' '.join(said)!r}); see {sim_child.log}", file=sys.stderr)
            return 1
        endpoint = f"tcp/127.0.0.1:{args.zenoh_port}"
        children.append(_Child("gateway", [*_REHAP, "gateway", "--serial", f"socket://{said[1]}",
                                           "--device-id", args.device_id, "--listen", endpoint,
                                           "--db", str(data_dir / f"gateway-{args.device_id}.sqlite3")],
                               data_dir / "gateway.log"))
        web = _Child("webapp", [*_REHAP, "web", "--port", str(args.port), "--db", db_url, "--connect", endpoint],
                     data_dir / "web.log")
        children.append(web)
        url = (web.first_line(60.0) or "").removeprefix("rehap web: ")
        if not url.startswith("http://"):
            print(f"rehap up: the webapp did not start; see {web.log}", file=sys.stderr)
            return 1
        print(f"Rehap is running on loopback:\n"
              f"  console     {url}   (API: {url}docs)\n"
              f"  simulator   rehap-sim on {said[1]}\n"
              f"  gateway     device {args.device_id!r}, Zenoh router {endpoint}\n"
              f"  data, logs  {data_dir}\n"
              f"Ctrl-C stops everything.", flush=True)
        while not stop.is_set():
            for child in children:
                if child.proc.poll() is not None:
                    print(f"rehap up: {child.name} stopped (exit {child.proc.returncode}); see {child.log}",
                          file=sys.stderr)
                    return 1
            stop.wait(0.2)
        return 0
    finally:
        for child in reversed(children):
            child.stop()
        if stop.is_set():
            print("rehap up: stopped", flush=True)
