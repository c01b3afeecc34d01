"""The real `rehap` command, run as a therapist or a script would."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REHAP = shutil.which("rehap", path=str(Path(sys.executable).parent))
LIBRARY = Path(__file__).parents[2] / "routines/library"


def rehap(*args, stdin=None):
    return subprocess.run([REHAP, *args], capture_output=True, text=True, input=stdin, timeout=60)


@pytest.fixture
def routine(tmp_path):
    def write(text, name="r.rehap"):
        path = tmp_path / name
        path.write_bytes(text.encode() if isinstance(text, str) else text)
        return str(path)

    return write


def test_check_exits_0_for_valid_routines_and_says_so(routine):
    result = rehap("routine", "check", routine("t10a20\nd1\n", "one.rehap"), routine("b5\n", "two.rehap"))
    assert result.returncode == 0, result.stderr
    assert "one.rehap: ok, 2 segments, 11 s" in result.stdout


def test_check_exits_1_and_prints_every_error_with_its_place(routine):
    good, bad = routine("a1", "good.rehap"), routine("a1\nq\nt5\n", "bad.rehap")
    result = rehap("routine", "check", good, bad)
    assert result.returncode == 1
    assert result.stderr.splitlines() == [
        f"{bad}:2:1: unknown command 'q'; expected a, b, d, t, repeat or end",
        f"{bad}:3:3: expected 'a<deg>' and/or 'b<deg>' after the t move's time",
    ]
    assert "good.rehap: ok" in result.stdout


def test_check_against_a_limits_file(routine, tmp_path):
    limits = tmp_path / "limits.json"
    limits.write_text(json.dumps({"femur": {"min_deg": 0, "max_deg": 30, "max_speed_deg_s": 5},
                                  "tibia": {"min_deg": 0, "max_deg": 90, "max_speed_deg_s": 5}}))
    result = rehap("routine", "check", routine("t60a40"), "--limits", str(limits))
    assert result.returncode == 1 and "outside the limits 0..30 deg" in result.stderr


def test_a_bad_limits_file_is_named_with_its_field(routine, tmp_path):
    limits = tmp_path / "limits.json"
    limits.write_text('{"femur": {"min_deg": 0, "max_deg": 300, "max_speed_deg_s": 5}, "tibia": {"min_deg": 0, "max_deg": 9}}')
    result = rehap("routine", "check", routine("a1"), "--limits", str(limits))
    assert result.returncode == 1
    assert f"{limits}: tibia.max_speed_deg_s: Field required" in result.stderr
    assert f"{limits}: femur.max_deg" not in result.stderr  # the envelope is checked once the fields are whole


def test_missing_file_is_a_clear_error():
    result = rehap("routine", "check", "/nonexistent/x.rehap")
    assert result.returncode == 1 and result.stderr.strip() == "/nonexistent/x.rehap: cannot read: No such file or directory"


def test_fmt_prints_the_canonical_text(routine):
    result = rehap("routine", "fmt", routine("\ufeffT5 A10 B20\r\nREPEAT 2\r\nd1\r\nEND\r\n"))
    assert result.returncode == 0 and result.stdout == "t5a10b20\nrepeat 2\n  d1\nend\n"


def test_info_json(routine):
    result = rehap("routine", "info", routine("t30a30b60\nd10"), "--json")
    info = json.loads(result.stdout)
    assert info["duration_s"] == 40.0 and info["segments"] == 2
    assert info["peak_speed_deg_s"] == {"femur": pytest.approx(2.602, abs=1e-3), "tibia": pytest.approx(5.204, abs=1e-3)}


def test_preview_json_from_zero_and_from_a_given_pose(routine):
    path = routine("t10a10b20")
    assert json.loads(rehap("routine", "preview", path, "--at", "10", "--json").stdout) == {"t": 10.0, "a": 10.0, "b": 20.0}
    mid = json.loads(rehap("routine", "preview", path, "--at", "5", "--json", "--from", "20,20").stdout)
    assert mid == {"t": 5.0, "a": pytest.approx(20 - 10 * 0.623046875), "b": 20.0}


@pytest.mark.parametrize("start", ["x", "1_0,0", "nan,0", "1,2,3"])
def test_bad_from_is_a_usage_error(routine, start):
    result = rehap("routine", "preview", routine("a1"), "--at", "1", "--from", start)
    assert result.returncode == 2 and "expected A,B in degrees" in result.stderr


@pytest.mark.parametrize("at", ["nan", "inf", "-inf", "1_0", "soon"])
def test_preview_refuses_a_time_that_is_not_a_number(routine, at):
    result = rehap("routine", "preview", routine("a1"), f"--at={at}", "--json")
    assert result.returncode == 2 and "expected a time in seconds" in result.stderr and not result.stdout


def test_reads_standard_input():
    result = rehap("routine", "check", "-", stdin="a5\n")
    assert result.returncode == 0 and result.stdout == "-: ok, 1 segment, 1.301 s\n"


def test_the_whole_library_checks_from_the_command_line():
    files = sorted(str(p) for p in LIBRARY.glob("*.rehap"))
    result = rehap("routine", "check", *files)
    assert result.returncode == 0, result.stderr
    assert result.stdout.count(": ok") == len(files) >= 5
