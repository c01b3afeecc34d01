"""`rehap routine check|fmt|info|preview`: the routine language from the shell.

Exit codes: 0 all good, 1 a routine or limits file is invalid or unreadable,
2 the command line itself is wrong (argparse).
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
from pathlib import Path

from . import DEFAULT_LIMITS, Limits, LimitsError, Pose, RoutineError, compile_routine, decode, format_routine, parse, parse_limits


class _Failure(Exception):
    """A problem already worded for the user."""


def _read(path: str) -> bytes:
    try:
        return sys.stdin.buffer.read() if path == "-" else Path(path).read_bytes()
    except OSError as exc:
        raise _Failure(f"{path}: cannot read: {exc.strerror or exc}") from None


def _limits(path: str | None) -> Limits:
    if path is None:
        return DEFAULT_LIMITS
    try:
        return parse_limits(decode(_read(path), path), path)
    except (LimitsError, RoutineError) as exc:
        raise _Failure(str(exc)) from None


_DEGREES = r"\s*[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)\s*"


def _pose(text: str) -> Pose:
    if not re.fullmatch(f"{_DEGREES},{_DEGREES}", text):
        raise argparse.ArgumentTypeError(f"expected A,B in degrees (e.g. 10,45), got {text!r}")
    femur, tibia = (float(part) for part in text.split(","))
    return Pose(femur, tibia)


def _seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not math.isfinite(value) or "_" in text:
        raise argparse.ArgumentTypeError(f"expected a time in seconds, got {text!r}")
    return value


def _compile(path: str, limits: Limits, start: Pose):
    name = "<stdin>" if path == "-" else path
    return compile_routine(parse(decode(_read(path), name), name), limits, start)


def _guarded(command):
    def run(args: argparse.Namespace) -> int:
        try:
            return command(args)
        except (RoutineError, _Failure) as exc:
            print(exc, file=sys.stderr)
            return 1

    return run


def _check(args: argparse.Namespace) -> int:
    limits = _limits(args.limits)  # a bad limits file fails every routine: say so once
    failed = 0
    for path in args.files:
        try:
            compiled = _compile(path, limits, args.start)
        except (RoutineError, _Failure) as exc:
            print(exc, file=sys.stderr)
            failed += 1
            continue
        if not args.quiet:
            print(f"{path}: ok, {_segments_text(len(compiled.segments))}, {_duration_text(compiled.duration_s)}")
    return 1 if failed else 0


def _segments_text(count: int) -> str:
    return f"{count} segment" if count == 1 else f"{count} segments"


def _duration_text(seconds: float) -> str:
    minutes, rest = divmod(seconds, 60)
    hours, minutes = divmod(int(minutes), 60)
    if hours:
        return f"{hours} h {minutes} min {rest:g} s"
    return f"{minutes} min {rest:g} s" if minutes else f"{rest:g} s"


def _fmt(args: argparse.Namespace) -> int:
    name = "<stdin>" if args.file == "-" else args.file
    sys.stdout.write(format_routine(parse(decode(_read(args.file), name), name)))
    return 0


def _info(args: argparse.Namespace) -> int:
    compiled = _compile(args.file, _limits(args.limits), args.start)
    peak = compiled.peak_speed_deg_s()
    info = {
        "file": args.file,
        "duration_s": compiled.duration_s,
        "segments": len(compiled.segments),
        "peak_speed_deg_s": {link: round(value, 3) for link, value in peak.items()},
        "end": {"a": compiled.end.femur_deg, "b": compiled.end.tibia_deg},
    }
    if args.json:
        print(json.dumps(info))
    else:
        print(f"{args.file}: {_duration_text(compiled.duration_s)}, {_segments_text(len(compiled.segments))}")
        print(f"  peak speed: femur {peak['femur']:.2f} deg/s, tibia {peak['tibia']:.2f} deg/s")
        print(f"  ends at: a{compiled.end.femur_deg:g} b{compiled.end.tibia_deg:g}")
    return 0


def _preview(args: argparse.Namespace) -> int:
    compiled = _compile(args.file, _limits(args.limits), args.start)
    pose = compiled.pose_at(args.at)
    if args.json:
        print(json.dumps({"t": args.at, "a": pose.femur_deg, "b": pose.tibia_deg}))
    else:
        print(f"t={args.at:g} s: a={pose.femur_deg:.3f} deg, b={pose.tibia_deg:.3f} deg")
    return 0


def register(commands: argparse._SubParsersAction) -> None:
    routine = commands.add_parser("routine", help="check, format and inspect therapy routines")
    actions = routine.add_subparsers(dest="action", metavar="ACTION", required=True)

    def common(parser: argparse.ArgumentParser) -> None:
        parser.add_argument("--limits", metavar="FILE", help="patient limits (JSON, see routines/LANGUAGE.md)")
        parser.add_argument(
            "--from", dest="start", type=_pose, default=Pose(), metavar="A,B",
            help="start angles of femur and tibia in degrees (default 0,0)",
        )

    check = actions.add_parser("check", help="validate routines; exit 1 if any is invalid")
    check.add_argument("files", nargs="+", metavar="FILE")
    check.add_argument("-q", "--quiet", action="store_true", help="print errors only")
    common(check)
    check.set_defaults(run=_guarded(_check))

    fmt = actions.add_parser("fmt", help="print the routine in canonical form")
    fmt.add_argument("file", metavar="FILE")
    fmt.set_defaults(run=_guarded(_fmt))

    info = actions.add_parser("info", help="duration, segments and peak speeds")
    info.add_argument("file", metavar="FILE")
    info.add_argument("--json", action="store_true")
    common(info)
    info.set_defaults(run=_guarded(_info))

    preview = actions.add_parser("preview", help="angles of both links at a time")
    preview.add_argument("file", metavar="FILE")
    preview.add_argument("--at", type=_seconds, required=True, metavar="SECONDS")
    preview.add_argument("--json", action="store_true")
    common(preview)
    preview.set_defaults(run=_guarded(_preview))
