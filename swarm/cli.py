"""The `swarm` command: wires world, agent and exchange together; the logic lives in the packages."""

from __future__ import annotations

import argparse
import sys


class CliError(Exception):
    """A user error: printed as one line, exit code 2, no traceback."""


def _add_map_commands(sub: argparse._SubParsersAction) -> None:
    """`swarm map list`, `swarm map show NAME --out map.png` (owned by swarm.world)."""


def _add_router_command(sub: argparse._SubParsersAction) -> None:
    """`swarm router` (owned by swarm.exchange)."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="swarm", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    _add_map_commands(sub)
    _add_router_command(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.run(args) or 0)
    except CliError as exc:
        print(f"swarm: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
