"""The `swarm` command: wires world, agent and exchange together; the logic lives in packages."""

from __future__ import annotations

import argparse
import json
import signal
import sys
from pathlib import Path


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


def _add_keys_command(sub: argparse._SubParsersAction) -> None:
    """`swarm keys` (owned by swarm.exchange): a swarm's credentials, for hosts to share."""
    parser = sub.add_parser("keys", help="make a swarm's credentials: a roster of public keys "
                            "and one private key per robot")
    parser.add_argument("-n", "--robots", type=int, default=3,
                        help="robots robot0..robot(N-1) (default 3)")
    parser.add_argument("--ids", help="comma-separated agent ids instead of robot0..")
    parser.add_argument("--out", default="keys", help="folder to write (default keys)")

    def run(args: argparse.Namespace) -> int:
        from swarm.exchange.credentials import provision

        ids = _names(args.ids) or tuple(f"robot{i}" for i in range(args.robots))
        if not ids or args.robots < 1:
            raise CliError("keys: need at least one robot")
        try:
            roster = provision(args.out, ids)
        except (OSError, ValueError) as exc:
            raise CliError(f"keys: {exc}") from None
        print(f"wrote {roster} and a private key <id>.key for each of {', '.join(ids)}: "
              f"the roster goes to every host, each key to its robot's host only")
        return 0

    parser.set_defaults(run=run)


def _run_options() -> argparse.ArgumentParser:
    """Options shared by every command that runs robots: config file and its common overrides."""
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--config", metavar="FILE", help="TOML config file ([agent], [forest], "
                        "[launch] tables; flags override it)")
    common.add_argument("--map", help="map name (see `swarm map list`) or random:SEED")
    common.add_argument("--mode", help="blind, solo, exchange or oracle")
    common.add_argument("--seed", type=int, help="seed of the run (robots derive their own)")
    common.add_argument("--time-limit", type=float, help="sim seconds before a robot gives up")
    common.add_argument("--pace", type=float, help="sim seconds per wall second at most "
                        "(e.g. 1 for real time; default: as fast as the machine runs)")
    common.add_argument("--quiet", action="store_true", help="no progress output")
    return common


def _sections(args: argparse.Namespace) -> dict:
    """The config file's sections with this command line's flags applied."""
    from swarm import config

    try:
        sections = config.load(args.config)
        sections["agent"] = sections["agent"].replace(
            map=args.map, mode=args.mode, seed=args.seed, time_limit=args.time_limit,
            pace=getattr(args, "pace", None), robot=getattr(args, "robot", None))
        launch = {k: getattr(args, k, None) for k in ("robots", "swarm_id", "out", "rerun")}
        sections["launch"] = sections["launch"].replace(**launch)
    except config.ConfigError as exc:
        raise CliError(str(exc)) from None
    _check_map(sections["agent"].map)
    return sections


def _check_map(name: str):
    from swarm.world.maps import UnknownMapError, load_map

    try:
        return load_map(name)
    except UnknownMapError as exc:
        raise CliError(str(exc)) from None


def _add_agent_commands(sub: argparse._SubParsersAction) -> None:
    """`swarm agent`, `swarm launch`, `swarm demo`, `swarm config show`."""
    common = _run_options()

    agent = sub.add_parser("agent", parents=[common], help="run one robot (one process)")
    agent.add_argument("--robot", type=int, help="robot index 0..7: its start and goals")
    agent.add_argument("--swarm-id", default="local", help="swarm this robot belongs to")
    agent.add_argument("--zenoh-mode", choices=("peer", "client"),
                       help="default: the mode in --zenoh-config, else peer")
    agent.add_argument("--listen", default="", help="zenoh endpoints to listen on, comma-separated")
    agent.add_argument("--connect", default="", help="zenoh endpoints to connect to, "
                       "comma-separated")
    agent.add_argument("--zenoh-config", metavar="FILE", help="a zenoh json5 config file")
    agent.add_argument("--key", metavar="FILE", help="this robot's private key (exchange mode; "
                       "`swarm keys` makes one per robot)")
    agent.add_argument("--roster", metavar="FILE", help="the swarm's roster of public keys "
                       "(exchange mode)")
    agent.add_argument("--expect-peers", type=int, default=0,
                       help="wait (up to a minute) for this many peers before starting")
    agent.add_argument("--out", default="runs/latest", help="folder for record and checkpoint")
    agent.add_argument("--rerun", default="", metavar="FILE.rrd", help="save telemetry here")
    agent.add_argument("--recording-id", default="", help="rerun recording id (default: swarm id)")
    agent.add_argument("--resume", action="store_true", help="start from the saved forest")
    agent.set_defaults(run=_run_agent)

    launch = sub.add_parser("launch", parents=[common], help="run N robots as processes here")
    launch.add_argument("-n", "--robots", type=int, help="number of robots (default 3)")
    launch.add_argument("--swarm-id", help="swarm id (default local)")
    launch.add_argument("--out", help="folder for records, logs, checkpoints")
    launch.add_argument("--rerun", metavar="FILE.rrd", help="save the merged recording here")
    launch.add_argument("--resume", action="store_true", help="robots start from saved forests")
    launch.add_argument("--keys", metavar="DIR", help="the robots' credentials (roster.json, "
                        "robotI.key; default: new ones in OUT/keys)")
    launch.set_defaults(run=_run_launch)

    demo = sub.add_parser("demo", parents=[common],
                          help="3 robots with exchange on the bands map, recording saved")
    demo.set_defaults(run=_run_demo, robots=3, swarm_id=None, out="runs/demo",
                      rerun="runs/demo/demo.rrd", resume=False, keys=None)

    cfg = sub.add_parser("config", help="show the effective configuration")
    csub = cfg.add_subparsers(dest="config_command", required=True, metavar="CONFIG_COMMAND")
    show = csub.add_parser("show", parents=[common], help="print the config as TOML")
    show.set_defaults(run=_run_config_show)


def _run_agent(args: argparse.Namespace) -> int:
    from swarm.agent.loop import Agent, robot_seeds
    from swarm.agent.telemetry import Recorder
    from swarm.world.world import World

    cfg = _sections(args)["agent"]
    world_seed, _ = robot_seeds(cfg.seed, cfg.robot)
    world = World(_check_map(cfg.map), start=cfg.robot, seed=world_seed)
    agent_id = f"robot{cfg.robot}"
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    mesh = _mesh(args, agent_id) if cfg.mode == "exchange" else None
    recorder = (Recorder(args.rerun, args.recording_id or args.swarm_id, agent_id)
                if args.rerun else None)

    def progress(line: dict) -> None:
        if not args.quiet:
            print(json.dumps(line), flush=True)

    try:
        record = Agent(cfg, world, gossip=mesh, recorder=recorder, out_dir=out,
                       resume=args.resume, expect_peers=args.expect_peers,
                       progress=progress).run()
    finally:
        if mesh is not None:
            mesh.close()
    progress({"robot": cfg.robot, "t": round(record.sim_time, 1), "status": record.status,
              "goals": len(record.goal_times), "of": record.goals,
              "goal_times": record.goal_times})
    return 0


def _mesh(args: argparse.Namespace, agent_id: str):
    from swarm.exchange.config import MeshConfig
    from swarm.exchange.credentials import CredentialError, Identity, Roster
    from swarm.exchange.mesh import Mesh

    if not (args.key and args.roster):
        raise CliError("exchange mode needs --key and --roster: `swarm keys` makes them "
                       "(`swarm launch` makes its own)")
    try:
        config = MeshConfig(swarm_id=args.swarm_id, agent_id=agent_id,
                            mode=args.zenoh_mode or _file_mode(args.zenoh_config),
                            listen=args.listen, connect=args.connect,
                            config_file=args.zenoh_config)
        identity, roster = Identity.load(args.key), Roster.load(args.roster)
        return Mesh(config, identity, roster)
    except CredentialError as exc:
        raise CliError(str(exc)) from None
    except ValueError as exc:
        raise CliError(f"mesh: {exc}") from None


def _file_mode(path: str | None) -> str:
    """The mode a zenoh config file sets (peer without a file or a mode in it)."""
    if path is None:
        return "peer"
    import zenoh

    try:
        mode = json.loads(zenoh.Config.from_file(path).get_json("mode") or "null")
    except (zenoh.ZError, ValueError) as exc:
        raise CliError(f"--zenoh-config {path}: {exc}") from None
    return mode if mode in ("peer", "client") else "peer"


def _run_launch(args: argparse.Namespace) -> int:
    from swarm.launch import check_keys, launch, summary_table

    sections = _sections(args)
    cfg, run = sections["agent"], sections["launch"]
    keys = Path(args.keys) if args.keys else None
    if keys is not None:
        try:
            check_keys(keys, run.robots)
        except FileNotFoundError as exc:
            raise CliError(f"--keys: {exc}") from None
    agent_args = {"map": cfg.map, "mode": cfg.mode, "seed": cfg.seed,
                  "time_limit": cfg.time_limit, "pace": cfg.pace or None,
                  "config": args.config, "resume": args.resume,
                  "recording_id": f"{run.swarm_id}-{cfg.seed}"}
    if not args.quiet:
        print(f"launching {run.robots} robots on {cfg.map} in {cfg.mode} mode, seed {cfg.seed}; "
              f"records in {run.out}", file=sys.stderr)
    code, records = launch(run.robots, agent_args, Path(run.out), run.swarm_id, run.rerun,
                           echo=not args.quiet, keys=keys)
    print(summary_table(records))
    if run.rerun:
        print(f"recording saved: {run.rerun} (open it with `rerun {run.rerun}`)")
    for r in records:
        if r["status"] in ("crashed", "missing"):
            print(f"robot{r['robot']} failed ({r['status']}, exit code {r.get('exit_code')}); "
                  f"see {run.out}/robot{r['robot']}.log", file=sys.stderr)
    return code


def _run_demo(args: argparse.Namespace) -> int:
    args.mode = args.mode or "exchange"
    return _run_launch(args)


def _run_config_show(args: argparse.Namespace) -> int:
    from swarm import config

    print(config.to_toml(_sections(args)), end="")
    return 0


def _add_experiment_command(sub: argparse._SubParsersAction) -> None:
    """`swarm experiment`: the paper's protocol, with statistics, a table and plots."""
    p = sub.add_parser("experiment", help="run the paper's experiment (maps x robots x modes x "
                       "trials) and write its table and plots")
    p.add_argument("--quick", action="store_true", help="a small protocol that runs in minutes")
    p.add_argument("--maps", help="comma-separated map names (default: the 3 reference maps)")
    p.add_argument("--robots", help="comma-separated robot counts (default 2,3)")
    p.add_argument("--modes", help="comma-separated modes (default blind,solo,exchange,oracle)")
    p.add_argument("--trials", type=int, help="trials of solo and exchange (default 25)")
    p.add_argument("--reference-trials", type=int,
                   help="trials of blind and oracle, which do not depend on the seed (default 1)")
    p.add_argument("--seed", type=int, help="base seed of the trials (default 0)")
    p.add_argument("--time-limit", type=float, help="sim seconds a robot may take (default 900)")
    p.add_argument("--config", metavar="FILE", help="TOML config passed to every agent")
    p.add_argument("--jobs", type=int, help="trials run at once (default: the machine's cores)")
    p.add_argument("--out", default="runs/experiment", help="results folder (resumes from it)")
    p.add_argument("--report-only", action="store_true", help="only redo the table and plots")
    p.set_defaults(run=_run_experiment)


def _run_experiment(args: argparse.Namespace) -> int:
    import dataclasses
    import shlex

    from swarm import experiment, report

    base = experiment.QUICK if args.quick else experiment.Protocol()
    changes = {"maps": _names(args.maps), "robots": _counts(args.robots),
               "modes": _names(args.modes), "trials": args.trials,
               "reference_trials": args.reference_trials, "seed": args.seed,
               "time_limit": args.time_limit, "config": args.config}
    protocol = dataclasses.replace(base, **{k: v for k, v in changes.items() if v is not None})
    from swarm.config import MODES

    for name in protocol.maps:
        _check_map(name)
    bad = [m for m in protocol.modes if m not in MODES]
    if bad:
        raise CliError(f"unknown mode {bad[0]!r} (known: {', '.join(MODES)})")
    if protocol.trials < 1 or protocol.reference_trials < 1 or protocol.time_limit <= 0:
        raise CliError("--trials and --reference-trials must be >= 1, --time-limit > 0")
    if any(not 1 <= n <= 8 for n in protocol.robots):
        raise CliError("--robots: each count must be 1..8")
    if args.jobs is not None and args.jobs < 1:
        raise CliError("--jobs must be >= 1")
    out = Path(args.out)
    if args.report_only:
        records = experiment.load(out / "trials.jsonl")
        if not records:
            raise CliError(f"no trial records in {out / 'trials.jsonl'}")
    else:
        records = experiment.run(protocol, out, jobs=args.jobs)
    header = f"Command: `swarm {shlex.join(sys.argv[1:])}`" if not args.report_only else ""
    try:
        text = report.write(records, out, header=header)
    except RuntimeError as exc:
        raise CliError(str(exc)) from None
    print(text)
    print(f"table: {out / 'summary.md'}; plots: {out / 'times.png'}, {out / 'learning.png'}")
    failed = sum(r["status"] != "ok" for r in records)
    if failed:
        print(f"{failed} trial(s) failed: see the reason column of {out / 'trials.jsonl'}",
              file=sys.stderr)
    return 0


def _names(text: str | None) -> tuple[str, ...] | None:
    return None if text is None else tuple(p.strip() for p in text.split(",") if p.strip())


def _counts(text: str | None) -> tuple[int, ...] | None:
    if text is None:
        return None
    try:
        return tuple(int(p) for p in text.split(",") if p.strip())
    except ValueError:
        raise CliError(f"--robots: expected comma-separated integers, got {text!r}") from None


class _Parser(argparse.ArgumentParser):
    """argparse, but a bad argument is one line (``swarm <command>: error: ...``), exit code 2."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see `{self.prog} --help`)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="swarm", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    _add_map_commands(sub)
    _add_router_command(sub)
    _add_keys_command(sub)
    _add_agent_commands(sub)
    _add_experiment_command(sub)
    return parser


def _interrupt(signum, frame):
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command in ("launch", "demo", "experiment"):
        signal.signal(signal.SIGTERM, _interrupt)   # stop the agents started, as on Ctrl-C
    try:
        return int(args.run(args) or 0)
    except CliError as exc:
        print(f"swarm: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
