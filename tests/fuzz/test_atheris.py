"""The atheris harnesses (tests/fuzz/atheris_*.py), each in its own process
(libFuzzer ends it with its exit), from a fixed seed, for RUNS inputs or
SECONDS, whichever comes first. A failing input is written to the test's tmp
dir and its traceback shown; run the harness by hand on it to reproduce, or
for longer (``-max_total_time=600``) to search harder."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

HERE = Path(__file__).parent
RUNS = 50_000
SECONDS = 12


@pytest.mark.parametrize("harness", ["atheris_routines.py", "atheris_codec.py", "atheris_sender.py"])
def test_the_fuzzer_finds_no_failing_input(harness, tmp_path) -> None:
    done = subprocess.run(
        [sys.executable, str(HERE / harness), f"-runs={RUNS}", f"-max_total_time={SECONDS}", "-seed=1",
         f"-artifact_prefix={tmp_path}/", "-print_final_stats=1"],
        capture_output=True, text=True, timeout=SECONDS + 240, cwd=tmp_path)
    log = done.stdout + done.stderr
    crashes = sorted(p.name for p in tmp_path.glob("crash-*"))
    assert done.returncode == 0 and not crashes, f"exit {done.returncode}, {crashes}:\n{log[-4000:]}"
    runs = int(re.search(r"stat::number_of_executed_units:\s*(\d+)", log).group(1))
    assert runs >= 200, log[-2000:]  # it really fuzzed (a few hundred inputs even on a loaded machine)


# Inputs the fuzzer found that a harness wrongly failed on, run again each time (libFuzzer runs
# the files it is given, once each). The codec's: garbage that begins a frame whose CRC is right
# over the sent frame's bytes, found in CI steered by the CRC's comparison; that frame is data.
FOUND = {"atheris_codec.py": [bytes.fromhex("dbdb007e5b2ff389f7d08108") + bytes(77)]}


@pytest.mark.parametrize("harness,found", [(h, f) for h, inputs in FOUND.items() for f in inputs],
                         ids=lambda v: v if isinstance(v, str) else v[:6].hex())
def test_an_input_found_before_passes(harness, found, tmp_path) -> None:
    path = tmp_path / "found"
    path.write_bytes(found)
    done = subprocess.run([sys.executable, str(HERE / harness), str(path)],
                          capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert done.returncode == 0, (done.stdout + done.stderr)[-3000:]
