"""`rehap sim ARGS…`: runs the device simulator, rehap-sim, with ARGS as given.

rehap-sim is a C++ executable (device/sim) that `make` builds and links into
the venv's bin directory; this subcommand only finds it and replaces itself
with it, so signals, the pty it creates and its exit status are its own.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
from pathlib import Path

BINARY = "rehap-sim"


def find_sim_binary() -> Path | None:
    """$REHAP_SIM, else rehap-sim next to this interpreter (the venv's bin), else on PATH."""
    explicit = os.environ.get("REHAP_SIM")
    candidates = [Path(explicit)] if explicit else []
    candidates.append(Path(sys.executable).parent / BINARY)
    found = shutil.which(BINARY)
    if found:
        candidates.append(Path(found))
    return next((c for c in candidates if c.is_file() and os.access(c, os.X_OK)), None)


def run_sim(args: argparse.Namespace) -> int:
    binary = find_sim_binary()
    if binary is None:
        print("rehap sim: rehap-sim is not built; run `make run` or `make test` (or set REHAP_SIM)", file=sys.stderr)
        return 127
    os.execv(binary, [str(binary), *args.sim_args])
    return 0  # not reached


def register_sim(commands: argparse._SubParsersAction) -> None:
    parser = commands.add_parser(
        "sim",
        help="run the device simulator (rehap-sim); arguments pass through",
        description="Runs rehap-sim with the arguments given, e.g. `rehap sim --pty` or "
        "`rehap sim --batch SCENARIO.json`; `rehap sim --help` is the simulator's own help.",
        add_help=False,
        prefix_chars="+",  # no options of its own: every "-…" argument belongs to rehap-sim
    )
    parser.add_argument("sim_args", nargs=argparse.REMAINDER)
    parser.set_defaults(run=run_sim)
