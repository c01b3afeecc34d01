"""`rehap`: one command, with a subcommand from each installed Rehap package.

Packages contribute subcommands through the `rehap.commands` entry-point
group: each entry point is a function that takes argparse's subparsers,
adds its parser and sets `run` (a function of the parsed args returning the
exit code). This package is the lowest layer, so the dispatcher lives here.
"""

from __future__ import annotations

import argparse
import sys
from importlib.metadata import entry_points


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="rehap", description="Rehap: lower-limb rehabilitation robot software.")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for entry in sorted(entry_points(group="rehap.commands"), key=lambda e: e.name):
        entry.load()(commands)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.run(args) or 0)
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        sys.stderr.close()  # e.g. `rehap routine fmt x | head`: not an error of ours
        return 0


if __name__ == "__main__":
    sys.exit(main())
