"""The `swarm` command: wires world, agent and exchange together; the logic lives in packages."""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import sys
import threading
import time
from pathlib import Path


class CliError(Exception):
    """A user error: printed as one line, exit code 2, no traceback."""


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid int value: {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be 1 or more, got {value}")
    return value


def _folder(path: str | Path, flag: str = "--out") -> Path:
    """``path`` made and proven writable, or a one-line error naming ``flag``."""
    from swarm.files import PathError, check_folder

    try:
        return check_folder(path)
    except PathError as exc:
        raise CliError(f"{flag}: {exc}") from None


def _target(path: str | Path, flag: str) -> Path:
    """A file that can be written at ``path`` once the run is done, or a one-line error."""
    from swarm.files import PathError, check_target

    try:
        return check_target(path)
    except PathError as exc:
        raise CliError(f"{flag}: {exc}") from None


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
    show.add_argument("--scale", type=_positive_int, default=6,
                      help="pixels per cell (default 6)")
    show.set_defaults(run=map_show)


def _add_router_command(sub: argparse._SubParsersAction) -> None:
    """`swarm router` (owned by swarm.exchange)."""
    parser = sub.add_parser("router", help="run a zenoh router for client-mode agents")
    parser.add_argument("--listen", action="append", metavar="ENDPOINT",
                        help="endpoint to listen on, repeatable (default tcp/127.0.0.1:7447)")
    parser.add_argument("--config", metavar="FILE", help="a zenoh json5 config file to start from")

    def run(args: argparse.Namespace) -> int:
        import zenoh

        from swarm.exchange.config import zenoh_reason
        from swarm.exchange.router import run_router

        try:
            return run_router(args.listen or (), args.config)
        except ValueError as exc:
            raise CliError(f"router: {exc}") from None
        except zenoh.ZError as exc:
            where = " ".join(args.listen or ()) + ": " if args.listen else ""
            raise CliError(f"router: {where}{zenoh_reason(exc)}") from None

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
    common.add_argument("--mode", help="blind, solo, exchange or oracle (see the README)")
    common.add_argument("--seed", type=int, help="seed of the run (robots derive their own)")
    common.add_argument("--time-limit", type=float, help="sim seconds before a robot gives up")
    common.add_argument("--pace", type=float, help="sim seconds per wall second at most "
                        "(e.g. 1 for real time; default: as fast as the machine runs)")
    common.add_argument("--comm-range", type=float, metavar="METRES", help="robots hear the "
                        "trees of peers within this range when sent (default: unlimited)")
    common.add_argument("--message-loss", type=float, metavar="P", help="share of heard "
                        "bundles lost, drawn from the seed (default 0)")
    common.add_argument("--fanout", type=int, metavar="K", help="peers each tree bundle is "
                        "sent to, in turn round the swarm (default 4; 0: every peer)")
    common.add_argument("--quiet", action="store_true", help="no progress output")
    return common


def _sections(args: argparse.Namespace) -> dict:
    """The config file's sections with this command line's flags applied."""
    from swarm import config

    try:
        sections = config.load(args.config)
        sections["agent"] = sections["agent"].replace(
            map=args.map, mode=args.mode, seed=args.seed, time_limit=args.time_limit,
            pace=getattr(args, "pace", None), robot=getattr(args, "robot", None),
            comm_range=args.comm_range, message_loss=args.message_loss, fanout=args.fanout)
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
    _add_agent(sub, common)
    _add_launch_and_demo(sub, common)
    cfg = sub.add_parser("config", help="show the effective configuration")
    csub = cfg.add_subparsers(dest="config_command", required=True, metavar="CONFIG_COMMAND")
    show = csub.add_parser("show", parents=[common], help="print the config as TOML")
    show.set_defaults(run=_run_config_show)


def _add_agent(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    agent = sub.add_parser("agent", parents=[common], help="run one robot (one process)")
    agent.add_argument("--robot", type=int, help="robot index 0..63: its start and goals")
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
    agent.add_argument("--rerun-connect", default="", metavar="URL",
                       help="also stream telemetry to this viewer (rerun+http://HOST:PORT/proxy)")
    agent.add_argument("--resume", action="store_true",
                       help="go on from the robot's checkpoint in --out")
    agent.add_argument("--parent-pid", type=int, metavar="PID", help="stop (checkpointing, "
                       "the record final) once process PID is no longer this one's parent: "
                       "`swarm launch` passes its own")
    agent.set_defaults(run=_run_agent)


def _add_launch_and_demo(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    launch = sub.add_parser("launch", parents=[common], help="run N robots as processes here")
    launch.add_argument("-n", "--robots", type=int, help="number of robots (default 3)")
    launch.add_argument("--swarm-id", help="swarm id (default local)")
    launch.add_argument("--out", help="folder for records, logs, checkpoints")
    launch.add_argument("--rerun", metavar="FILE.rrd", help="save the merged recording here")
    launch.add_argument("--resume", action="store_true",
                        help="robots go on from their checkpoints in --out")
    launch.add_argument("--restart", choices=("off", "on-failure"), default="off",
                        help="on-failure: start a robot that crashed again, from its "
                        "checkpoint (default off)")
    launch.add_argument("--max-restarts", type=_positive_int, default=3,
                        help="restarts of one robot at most (default 3)")
    launch.add_argument("--keys", metavar="DIR", help="the robots' credentials (roster.json, "
                        "robotI.key; default: new ones in OUT/keys)")
    launch.set_defaults(run=_run_launch)
    demo = sub.add_parser("demo", parents=[common],
                          help="3 robots with exchange on the bands map, recording saved")
    for parser in (launch, demo):
        parser.add_argument("--view", action="store_true", help="watch the run live in rerun "
                            "(native viewer with a display, else a web viewer on 127.0.0.1)")
    demo.set_defaults(run=_run_demo, robots=3, swarm_id=None, out="runs/demo",
                      rerun="runs/demo/demo.rrd", resume=False, restart="off", max_restarts=3,
                      keys=None)


class _Output:
    """An agent's JSON lines on stdout, its launcher's pipe: a launcher that is gone (a broken
    pipe) costs the robot its progress lines, never its run."""

    def __init__(self, quiet: bool) -> None:
        self.quiet = quiet
        self.broken = False

    def line(self, item: dict, always: bool = False) -> None:
        if self.broken or (self.quiet and not always):
            return
        try:
            print(json.dumps(item), flush=True)
        except OSError:
            self.broken = True
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())


def _run_agent(args: argparse.Namespace) -> int:
    """One robot. Why it failed also goes to stdout as ``{"robot", "error"}``: its launcher
    prints it even when the log's disk is full."""
    output = _Output(args.quiet)
    try:
        return _agent(args, output)
    except Exception as exc:
        if args.parent_pid is not None:
            output.line({"robot": args.robot, "error": _reason(exc)}, always=True)
        raise


def _agent(args: argparse.Namespace, output: _Output) -> int:
    from swarm.agent import checkpoint
    from swarm.agent.checkpoint import CheckpointError
    from swarm.agent.kernels import warm
    from swarm.agent.loop import Agent, robot_seeds
    from swarm.agent.telemetry import Recorder, next_recording_part
    from swarm.files import remove_stale
    from swarm.world.world import World

    cfg = _sections(args)["agent"]
    agent_id = f"robot{cfg.robot}"
    if args.expect_peers < 0:
        raise CliError(f"--expect-peers: must be 0 or more, got {args.expect_peers}")
    mesh_config = _mesh_config(args, agent_id) if cfg.how.shares else None
    if args.resume:
        _check_resume(cfg, Path(args.out), [cfg.robot])
    out = _folder(args.out)
    if args.rerun:
        _target(args.rerun, "--rerun")
    remove_stale(out, f"{agent_id}.")
    if not args.resume:     # an earlier run's: a restart after a crash must not go on from it
        checkpoint.robot_path(out, cfg.robot).unlink(missing_ok=True)
    if args.parent_pid is not None:
        _stop_with_parent(args.parent_pid)
    world_seed, _ = robot_seeds(cfg.seed, cfg.robot)
    world = World(_check_map(cfg.map), start=cfg.robot, seed=world_seed)
    if mesh_config is not None:  # loaded before it joins, so that no peer waits on the loading
        warm()
    mesh = _open_mesh(mesh_config) if mesh_config is not None else None
    rerun = next_recording_part(args.rerun) if args.rerun and args.resume else args.rerun
    recorder = (Recorder(rerun, args.recording_id or args.swarm_id, agent_id, cfg.robot,
                         connect=args.rerun_connect or None) if rerun else None)
    try:
        agent = Agent(cfg, world, gossip=mesh, recorder=recorder, out_dir=out,
                      resume=args.resume, expect_peers=args.expect_peers, progress=output.line)
        if args.resume:
            print(f"resumed {out / agent_id}.ckpt at sim {agent.record.sim_time:.2f} s, "
                  f"goal {len(agent.record.goal_times)}/{agent.record.goals}",
                  file=sys.stderr, flush=True)
        record = agent.run()
    except CheckpointError as exc:
        raise CliError(f"--resume: {exc}") from None
    finally:
        if mesh is not None:
            mesh.close()
    output.line({"robot": cfg.robot, "t": round(record.sim_time, 1), "status": record.status,
                 "goals": len(record.goal_times), "of": record.goals,
                 "goal_times": record.goal_times})
    return 0


def _check_resume(cfg, out: Path, robots) -> None:
    """Refuse ``--resume`` before anything starts where a robot's checkpoint is missing or bad:
    a folder without one is not a run to go on with, and starting fresh there would pass for
    a resume."""
    import dataclasses

    from swarm.agent import checkpoint
    from swarm.agent.loop import check_state

    for robot in robots:
        mine = dataclasses.replace(cfg, robot=robot)
        try:
            checkpoint.restore(checkpoint.robot_path(out, robot),
                               lambda state, mine=mine: check_state(state, mine))
        except checkpoint.CheckpointError as exc:
            raise CliError(f"--resume: {exc}") from None


def _stop_with_parent(pid: int) -> None:
    """SIGTERM this process (it checkpoints and ends its record) once ``pid``, its launcher, is
    no longer its parent: a launcher killed outright leaves no robot running unwatched."""

    def watch() -> None:
        while os.getppid() == pid:
            time.sleep(0.2)
        os.kill(os.getpid(), signal.SIGTERM)

    threading.Thread(target=watch, name="parent-watch", daemon=True).start()


def _reason(exc: BaseException) -> str:
    """One line for what ended a run."""
    if isinstance(exc, OSError) and exc.filename:
        return f"{exc.filename}: {exc.strerror}"
    if isinstance(exc, CliError | OSError):
        return str(exc)
    return f"{type(exc).__name__}: {exc}"


def _check_swarm_id(swarm_id: str) -> None:
    from swarm.exchange.keys import validate_id

    try:
        validate_id(swarm_id, "--swarm-id")
    except ValueError as exc:
        raise CliError(str(exc)) from None


def _mesh_config(args: argparse.Namespace, agent_id: str):
    """The mesh's config and this robot's credentials, checked before any work starts."""
    from swarm.exchange.config import MeshConfig
    from swarm.exchange.credentials import CredentialError, Identity, Roster

    try:
        config = MeshConfig(swarm_id=args.swarm_id, agent_id=agent_id,
                            mode=args.zenoh_mode or _file_mode(args.zenoh_config),
                            listen=args.listen, connect=args.connect,
                            config_file=args.zenoh_config)
        if not (args.key and args.roster):
            raise CliError("exchange mode needs --key and --roster: `swarm keys` makes them "
                           "(`swarm launch` makes its own)")
        return config, Identity.load(args.key), Roster.load(args.roster)
    except CredentialError as exc:
        raise CliError(str(exc)) from None
    except ValueError as exc:
        raise CliError(f"mesh: {exc}") from None


def _open_mesh(prepared):
    import zenoh

    from swarm.exchange.config import zenoh_reason
    from swarm.exchange.mesh import Mesh

    try:
        return Mesh(*prepared)
    except zenoh.ZError as exc:
        raise CliError(f"mesh: {zenoh_reason(exc)}") from None


def _file_mode(path: str | None) -> str:
    """The mode a zenoh config file sets (peer without a file or a mode in it)."""
    if path is None:
        return "peer"
    import zenoh

    from swarm.exchange.config import zenoh_reason

    try:
        mode = json.loads(zenoh.Config.from_file(path).get_json("mode") or "null")
    except (zenoh.ZError, ValueError) as exc:
        raise CliError(f"--zenoh-config {path}: {zenoh_reason(exc)}") from None
    return mode if mode in ("peer", "client") else "peer"


def _run_launch(args: argparse.Namespace) -> int:
    from swarm.launch import RestartPolicy, check_keys, launch, summary_table

    sections = _sections(args)
    cfg, run = sections["agent"], sections["launch"]
    _check_swarm_id(run.swarm_id)
    keys = Path(args.keys) if args.keys else None
    if keys is not None:
        try:
            check_keys(keys, run.robots)
        except FileNotFoundError as exc:
            raise CliError(f"--keys: {exc}") from None
    if args.resume:
        _check_resume(cfg, Path(run.out), range(run.robots))
    out = _folder(run.out)
    if run.rerun:
        _target(run.rerun, "--rerun")
    agent_args = {"map": cfg.map, "mode": cfg.mode, "seed": cfg.seed,
                  "time_limit": cfg.time_limit, "pace": cfg.pace or None,
                  "config": args.config, "resume": args.resume,
                  "comm_range": args.comm_range, "message_loss": args.message_loss,
                  "fanout": args.fanout,
                  "recording_id": f"{run.swarm_id}-{cfg.seed}"}
    if not args.quiet:
        print(f"launching {run.robots} robots on {cfg.map} in {cfg.mode} mode, seed {cfg.seed}; "
              f"records in {run.out}", file=sys.stderr)
    rerun = run.rerun or (str(out / "swarm.rrd") if args.view else "")
    viewer = _live_view(agent_args, run, cfg) if args.view else None
    try:
        code, records = launch(run.robots, agent_args, out, run.swarm_id, rerun,
                               echo=not args.quiet,
                               restart=RestartPolicy(args.restart, args.max_restarts),
                               keys=keys)
        print(summary_table(records))
        if rerun:
            print(f"recording saved: {rerun} (watch it with `swarm view {rerun}`)", flush=True)
        if viewer is not None:
            viewer.keep_open()
    finally:
        if viewer is not None:
            viewer.stop()
    for r in records:
        for k, earlier in enumerate(r.get("restarts", []), 1):
            print(f"robot{r['robot']} restarted ({k}) after exit code {earlier['exit_code']}"
                  f"{': ' + earlier['reason'] if earlier['reason'] else ''}", file=sys.stderr)
        if r["status"] in ("crashed", "missing"):
            reason = f": {r['reason']}" if r.get("reason") else ""
            print(f"robot{r['robot']} failed ({r['status']}, exit code {r.get('exit_code')})"
                  f"{reason}; see {run.out}/robot{r['robot']}.log", file=sys.stderr)
    return code


def _live_view(agent_args: dict, run, cfg):
    """Start a viewer for the run, give it the layout, and have the agents stream to it."""
    from swarm import view

    try:
        viewer = view.start_viewer()
    except view.ViewerError as exc:
        raise CliError(str(exc)) from None
    agent_args["rerun_connect"] = viewer.connect
    view.send_blueprint(viewer.connect, agent_args["recording_id"],
                        [f"robot{i}" for i in range(run.robots)], _check_map(cfg.map))
    viewer.announce("watch the run live")
    return viewer


def _add_view_command(sub: argparse._SubParsersAction) -> None:
    """`swarm view FILE.rrd`: a saved recording in rerun, as `--view` shows a run live."""
    p = sub.add_parser("view", help="watch a saved recording (native viewer with a display, "
                       "else a web viewer on 127.0.0.1)")
    p.add_argument("file", metavar="FILE.rrd", help="a recording, e.g. runs/demo/demo.rrd")
    p.add_argument("--web", action="store_true", help="the web viewer even with a display")

    def run(args: argparse.Namespace) -> int:
        from swarm import view

        try:
            view.check_recording(Path(args.file))
            viewer = view.start_viewer([Path(args.file)], web=args.web or None)
        except view.ViewerError as exc:
            raise CliError(str(exc)) from None
        try:
            viewer.announce(f"showing {args.file}")
            viewer.wait()
        except KeyboardInterrupt:
            pass  # Ctrl-C or SIGTERM closes it, even one that comes before the wait began
        finally:
            viewer.stop()
        return 0

    p.set_defaults(run=run)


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
    p.add_argument("--maps", help="comma-separated map names or families such as random:0-19 "
                   "(default: the 3 reference maps)")
    p.add_argument("--robots", help="comma-separated robot counts (default 2,3)")
    p.add_argument("--modes", help="comma-separated modes (default: all four)")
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
    import shlex

    from swarm import experiment, report

    try:
        report.require_extras()        # before any trial runs, not after all of them
    except RuntimeError as exc:
        raise CliError(str(exc)) from None
    protocol = _protocol(args)
    if args.jobs is not None and args.jobs < 1:
        raise CliError("--jobs must be >= 1")
    out = _folder(args.out)
    if args.report_only:
        records = experiment.load(out / "trials.jsonl")
        if not records:
            raise CliError(f"no trial records in {out / 'trials.jsonl'}")
    else:
        records = experiment.run(protocol, out, jobs=args.jobs)
    header = f"Command: `swarm {shlex.join(sys.argv[1:])}`" if not args.report_only else ""
    text = report.write(records, out, header=header)
    print(text)
    plots = [out / name for name in ("times.png", "learning.png", "family.png")
             if (out / name).exists()]
    print(f"table: {out / 'summary.md'}; plots: {', '.join(map(str, plots))}")
    failed = sum(r["status"] != "ok" for r in records)
    if failed:
        print(f"{failed} trial(s) failed: see the reason column of {out / 'trials.jsonl'}",
              file=sys.stderr)
    return 0


def _maps(text: str | None) -> tuple[str, ...] | None:
    """--maps: names and families (random:A-B), comma-separated."""
    from swarm.world.maps import UnknownMapError, map_names

    try:
        return None if text is None else tuple(m for n in _names(text) for m in map_names(n))
    except UnknownMapError as exc:
        raise CliError(str(exc)) from None


def _protocol(args: argparse.Namespace):
    """The experiment's protocol from its flags, every value checked (its config file too)."""
    import dataclasses

    from swarm import config, experiment

    base = experiment.QUICK if args.quick else experiment.Protocol()
    changes = {"maps": _maps(args.maps), "robots": _counts(args.robots),
               "modes": _names(args.modes), "trials": args.trials,
               "reference_trials": args.reference_trials, "seed": args.seed,
               "time_limit": args.time_limit, "config": args.config}
    protocol = dataclasses.replace(base, **{k: v for k, v in changes.items() if v is not None})
    for name in protocol.maps:
        _check_map(name)
    bad = [m for m in protocol.modes if m not in config.MODES]
    if bad:
        raise CliError(f"unknown mode {bad[0]!r} (known: {', '.join(config.MODES)})")
    if protocol.trials < 1 or protocol.reference_trials < 1 or protocol.time_limit <= 0:
        raise CliError("--trials and --reference-trials must be >= 1, --time-limit > 0")
    if any(not 1 <= n <= config.MAX_ROBOTS for n in protocol.robots):
        raise CliError(f"--robots: each count must be 1..{config.MAX_ROBOTS}")
    if protocol.seed < 0:
        raise CliError(f"--seed: must be 0 or more, got {protocol.seed}")
    try:
        config.load(protocol.config)
    except config.ConfigError as exc:
        raise CliError(str(exc)) from None
    return protocol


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
    _add_view_command(sub)
    return parser


def _interrupt(signum, frame):
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command in ("launch", "demo", "experiment", "agent", "view"):
        # stop the agents started, as on Ctrl-C (an agent's run replaces it: it checkpoints)
        signal.signal(signal.SIGTERM, _interrupt)
    try:
        return int(args.run(args) or 0)
    except CliError as exc:
        return _fail(f"swarm: error: {exc}", 2)
    except OSError as exc:                # a full disk, say: the run cannot go on
        return _fail(f"swarm: error: {_reason(exc)}", 1)
    except KeyboardInterrupt:
        return 130


def _fail(line: str, code: int) -> int:
    with contextlib.suppress(OSError):   # stderr may be a log on the disk that is full
        print(line, file=sys.stderr, flush=True)
    return code


if __name__ == "__main__":
    sys.exit(main())
