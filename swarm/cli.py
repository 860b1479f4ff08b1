"""The `swarm` command: wires world, agent and exchange together; the logic lives in the packages."""

from __future__ import annotations

import argparse
import sys


class CliError(Exception):
    """A user error: printed as one line, exit code 2, no traceback."""


def _add_map_commands(sub: argparse._SubParsersAction) -> None:
    """`swarm map list`, `swarm map show NAME --out map.png` (owned by swarm.world)."""

    def map_list(args: argparse.Namespace) -> int:
        from swarm.world.maps import MAP_DESCRIPTIONS

        for name, description in MAP_DESCRIPTIONS.items():
            print(f"{name:10s} {description}")
        print(f"{'random:N':10s} a random map from seed N (N >= 0)")
        return 0

    def map_show(args: argparse.Namespace) -> int:
        from swarm.world.maps import UnknownMapError, load_map
        from swarm.world.render import write_png

        try:
            m = load_map(args.name)
        except UnknownMapError as exc:
            raise CliError(str(exc)) from None
        try:
            path = write_png(m, args.out, scale=args.scale)
        except OSError as exc:
            raise CliError(f"cannot write {args.out}: {exc.strerror or exc}") from None
        print(f"wrote {path} ({m.name}: {m.shape[1]} x {m.shape[0]} cells of {m.cell_size} m)")
        return 0

    p = sub.add_parser("map", help="list the maps or draw one")
    msub = p.add_subparsers(dest="map_command", required=True, metavar="MAP_COMMAND")
    msub.add_parser("list", help="names of the maps, one line each").set_defaults(run=map_list)
    show = msub.add_parser("show", help="draw a map (terrain, passability, starts, goals) as PNG")
    show.add_argument("name", help="a map name from `swarm map list`, or random:N")
    show.add_argument("--out", default="map.png", help="PNG file to write (default map.png)")
    show.add_argument("--scale", type=int, default=6, help="pixels per cell (default 6)")
    show.set_defaults(run=map_show)


def _add_router_command(sub: argparse._SubParsersAction) -> None:
    """`swarm router` (owned by swarm.exchange)."""
    parser = sub.add_parser("router", help="run a zenoh router for client-mode agents")
    parser.add_argument("--listen", action="append", metavar="ENDPOINT",
                        help="endpoint to listen on, repeatable (default tcp/127.0.0.1:7447)")
    parser.add_argument("--config", metavar="FILE", help="a zenoh json5 config file to start from")

    def run(args: argparse.Namespace) -> int:
        import zenoh

        from swarm.exchange.router import run_router

        try:
            return run_router(args.listen or (), args.config)
        except zenoh.ZError as exc:
            raise CliError(f"router: {exc}") from None

    parser.set_defaults(run=run)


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
