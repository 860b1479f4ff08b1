"""`swarm launch`: real agent processes, real zenoh between them on 127.0.0.1, real MuJoCo."""

from __future__ import annotations

import contextlib
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from swarm.agent import checkpoint
from swarm.agent.loop import SHARE_XY_KEPT, Agent, robot_seeds
from swarm.config import AgentConfig
from swarm.launch import merge_recordings
from swarm.world.maps import load_map
from swarm.world.world import World


class Launch:
    """A `swarm launch` subprocess; cleanup stops it and every agent it started, by pid."""

    def __init__(self, out: Path, *args: str) -> None:
        self.out = out
        cmd = [sys.executable, "-m", "swarm", "launch", "--out", str(out), "--quiet", *args]
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     text=True, start_new_session=True)

    def pids(self, timeout: float = 120.0) -> dict[str, int]:
        path = self.out / "launch.json"
        end = time.monotonic() + timeout
        while not path.exists():
            assert time.monotonic() < end, "launcher wrote no launch.json"
            time.sleep(0.05)
        return json.loads(path.read_text())["pids"]

    def wait_for(self, robot: int, sim_time: float, timeout: float = 240.0) -> None:
        """Until robot ``robot``'s saved record has reached ``sim_time``."""
        path = self.out / f"robot{robot}.json"
        end = time.monotonic() + timeout
        while not (path.exists() and json.loads(path.read_text()).get("sim_time", 0) >= sim_time):
            assert time.monotonic() < end, f"robot{robot} never got to {sim_time} s"
            time.sleep(0.05)

    def wait(self, timeout: float = 150.0) -> tuple[int, str, str]:
        out, err = self.proc.communicate(timeout=timeout)
        return self.proc.returncode, out, err

    def records(self) -> dict[int, dict]:
        return {int(p.stem[5:]): json.loads(p.read_text()) for p in self.out.glob("robot*.json")}

    def cleanup(self) -> None:
        with contextlib.suppress(OSError, ValueError):
            for pid in json.loads((self.out / "launch.json").read_text())["pids"].values():
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, signal.SIGKILL)
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self.proc.pid, signal.SIGKILL)
        with contextlib.suppress(subprocess.TimeoutExpired):
            self.proc.wait(timeout=10)


@contextlib.contextmanager
def busy(processes: int):
    """``processes`` busy loops beside the block, killed by pid after it."""
    burners = [subprocess.Popen([sys.executable, "-c", "while True: pass"])
               for _ in range(processes)]
    try:
        yield
    finally:
        for burner in burners:
            burner.kill()
            burner.wait(timeout=10)


@pytest.fixture
def launches():
    started: list[Launch] = []
    yield lambda out, *args: started.append(Launch(out, *args)) or started[-1]
    for launch in started:
        launch.cleanup()


def test_three_robots_exchange_trees_within_the_lag_bound_and_record(tmp_path, launches):
    rrd = tmp_path / "all.rrd"
    run = launches(tmp_path / "run", "-n", "3", "--map", "bands", "--mode", "exchange",
                   "--seed", "1", "--time-limit", "50", "--rerun", str(rrd))
    code, out, err = run.wait()
    assert code == 0, err
    records = run.records()
    assert sorted(records) == [0, 1, 2]
    for robot, record in records.items():
        assert record["status"] in ("finished", "time_limit"), record["status"]
        assert record["trees_sent"] > 0
        assert record["trees_adopted"] > 0, f"robot{robot} adopted nothing"
        assert record["max_lag"] <= AgentConfig().lag_bound + 1e-9
        assert record["network"]["decoded"] > 0
    assert "| robot | status |" in out and "recording saved" in out
    printed = subprocess.run([str(Path(sys.executable).with_name("rerun")), "rrd", "print",
                              str(rrd)], capture_output=True, text=True, timeout=60).stdout
    for robot in range(3):
        for entity in ("pose", "trajectory", "path", "start", "goals", "belief", "forest/best",
                       "forest/mean", "forest/size", "accuracy", "samples", "adopted", "events"):
            assert f"/robots/robot{robot}/{entity} " in printed, (robot, entity)
    for entity in ("/terrain", "/truth", "/legend", "/viewport"):    # the last: the layout
        assert f"{entity} " in printed, entity


def test_sigkill_of_one_agent_is_reported_and_the_others_finish(tmp_path, launches):
    run = launches(tmp_path / "run", "-n", "3", "--map", "islands", "--mode", "exchange",
                   "--time-limit", "60")
    pids = run.pids()
    run.wait_for(1, sim_time=5.0)
    os.kill(pids["robot1"], signal.SIGKILL)
    code, out, err = run.wait()
    assert code != 0
    assert "robot1 failed (crashed" in err
    records = run.records()
    assert records[1]["status"] == "running"                # its last checkpoint, then killed
    for robot in (0, 2):
        assert records[robot]["status"] in ("finished", "time_limit")
        assert records[robot]["finished"] or records[robot]["sim_time"] >= 60.0


def test_merge_ignores_missing_parts(tmp_path):
    merge_recordings([tmp_path / "none.rrd"], tmp_path / "all.rrd")
    assert not (tmp_path / "all.rrd").exists()


def test_sigterm_to_the_launcher_stops_its_agents(tmp_path, launches):
    run = launches(tmp_path / "run", "-n", "2", "--map", "bands", "--mode", "solo",
                   "--time-limit", "600")
    pids = run.pids()
    for robot in (0, 1):
        run.wait_for(robot, sim_time=0.0)
    os.kill(run.proc.pid, signal.SIGTERM)
    code, out, err = run.wait(timeout=60)
    assert code != 0
    for pid in pids.values():                    # every agent it started is gone
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)
    saved = run.records()
    assert sorted(saved) == [0, 1]
    assert {saved[r]["status"] for r in saved} == {"terminated"}   # they saved on the way out


def _gone(pid: int) -> bool:
    """Whether ``pid`` has ended (a zombie not yet reaped by its new parent counts as ended)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(") ")[1].startswith("Z")
    except (OSError, IndexError):
        return True


def _wait_gone(pids, timeout: float) -> float:
    """Wall seconds until every one of ``pids`` has ended."""
    start = time.monotonic()
    while not all(_gone(pid) for pid in pids):
        assert time.monotonic() - start < timeout, f"still running: {pids}"
        time.sleep(0.02)
    return time.monotonic() - start


def test_sigkill_of_the_launcher_stops_every_agent_with_a_final_record(tmp_path, launches):
    """The agents do not outlive their launcher: each sees it gone, stops as on SIGTERM, and
    leaves a final record and its checkpoint as it was at the record's last control period."""
    run = launches(tmp_path / "run", "-n", "3", "--map", "islands", "--mode", "exchange",
                   "--seed", "1", "--time-limit", "300")
    pids = run.pids()
    for robot in range(3):
        run.wait_for(robot, sim_time=10.0)
    os.kill(run.proc.pid, signal.SIGKILL)          # the launcher alone, not its agents' groups
    took = _wait_gone(pids.values(), timeout=30)
    records = run.records()
    print(f"\nFIGURES launcher SIGKILL: agents gone {took:.2f} s later; "
          + ", ".join(f"robot{r} {rec['status']} at sim {rec['sim_time']:.1f}"
                      for r, rec in sorted(records.items())))
    assert sorted(records) == [0, 1, 2]
    for robot, record in records.items():
        assert record["status"] == "terminated", record["status"]
        saved = checkpoint.load(run.out / f"robot{robot}.ckpt")    # flushed where it stopped
        assert saved["record"]["sim_time"] == record["sim_time"]
        assert saved["forest"]["n_seen"] == record["samples"] > 0
    assert not list(run.out.glob("*.tmp"))
    for robot in range(3):
        assert "Traceback" not in (run.out / f"robot{robot}.log").read_text()


@pytest.mark.timeout(900)
def test_a_crashed_robot_is_restarted_from_its_checkpoint(tmp_path, launches):
    """One robot of three SIGKILLed mid-run: the launcher starts it again with ``--resume``,
    every robot ends, and the killed robot's record goes on from its last checkpoint (what it
    did before the kill is kept, the resume noted with how far its peers had run on)."""
    run = launches(tmp_path / "run", "-n", "3", "--map", "islands", "--mode", "exchange",
                   "--seed", "1", "--time-limit", "100", "--restart", "on-failure",
                   "--rerun", str(tmp_path / "run.rrd"))
    first = run.pids()["robot1"]
    run.wait_for(1, sim_time=20.0)
    before = json.loads((run.out / "robot1.json").read_text())
    os.kill(first, signal.SIGKILL)
    code, out, err = run.wait(timeout=800)
    assert code == 0, err
    records = run.records()
    assert all(r["status"] in ("finished", "time_limit") for r in records.values()), records
    launched = json.loads((run.out / "launch.json").read_text())
    assert launched["pids"]["robot1"] != first and launched["restarts"] == {"robot1": 1}
    assert "robot1 restarted (1) after exit code -9" in err and "failed" not in err
    resumed = re.search(r"resumed \S+robot1.ckpt at sim (\S+) s",
                        (run.out / "robot1.log").read_text())
    assert resumed
    killed = records[1]
    (note,) = killed["resumed"]
    assert note["from"] == pytest.approx(float(resumed.group(1)), abs=0.005)
    assert note["from"] >= round(before["sim_time"], 3)     # sim times carry float noise
    assert set(note["peers_ahead"]) <= {"robot0", "robot2"}
    assert killed["goal_times"][: len(before["goal_times"])] == before["goal_times"]
    assert killed["samples"] > before["samples"] and killed["sim_time"] > note["from"]
    assert killed["accuracy"][: len(before["accuracy"])] == before["accuracy"]
    # what it recorded before the kill is kept: the resumed run records to a part of its own
    assert all((run.out / name).stat().st_size > 0 for name in ("robot1.rrd", "robot1.part2.rrd"))
    assert (tmp_path / "run.rrd").stat().st_size > 0
    # where it was at each share instant (for the radio) is saved, and only the latest few
    shares = [ms for ms, _, _ in checkpoint.load(run.out / "robot1.ckpt")["sharing"]["share_xy"]]
    assert 2 <= len(shares) <= SHARE_XY_KEPT + 1 and set(np.diff(shares)) == {2000}
    print(f"\nFIGURES restart: robot1 killed after sim {before['sim_time']:.1f}, resumed at "
          f"{note['from']:.2f}, peers ahead {note['peers_ahead']}; goal times "
          + ", ".join(f"robot{r} {rec['goal_times']}" for r, rec in sorted(records.items())))


@pytest.mark.timeout(900)
def test_a_solo_robot_killed_and_restarted_ends_as_if_never_killed(tmp_path, launches):
    """Solo robots share nothing, so a resumed one owes nothing to timing: SIGKILLed mid-run and
    restarted by the launcher, its record is, wall time and resume note aside, the record of
    the same robot run without a kill (here in this process)."""
    run = launches(tmp_path / "run", "-n", "3", "--map", "islands", "--mode", "solo",
                   "--seed", "1", "--time-limit", "100", "--restart", "on-failure")
    first = run.pids()["robot1"]
    run.wait_for(1, sim_time=30.0)
    os.kill(first, signal.SIGKILL)
    code, out, err = run.wait(timeout=800)
    assert code == 0, err
    killed = run.records()[1]
    assert killed.pop("resumed")[0]["from"] >= 30.0
    cfg = AgentConfig(map="islands", robot=1, mode="solo", seed=1, time_limit=100)
    unkilled = Agent(cfg, World(load_map("islands"), start=1, seed=robot_seeds(1, 1)[0]),
                     out_dir=tmp_path).run()
    whole = json.loads(json.dumps(unkilled.__dict__))
    for record in (killed, whole):
        record.pop("wall_time")
    whole.pop("resumed")
    assert killed == whole
    print(f"\nFIGURES solo restart: robot1 goal times {killed['goal_times']} (killed) "
          f"== {whole['goal_times']} (not killed)")


def test_an_exchange_run_repeats_exactly_with_its_seed_even_under_load(tmp_path, launches):
    """Three robots, run twice: the second time beside two busy processes (started and killed
    here by pid), so the agents run at other speeds and messages arrive at other moments."""
    outcomes = []
    for k in range(2):
        with busy(2 * k):
            run = launches(tmp_path / f"run{k}", "-n", "3", "--map", "islands", "--mode",
                           "exchange", "--seed", "3", "--time-limit", "50")  # first trees 36-42 s
            code, _, err = run.wait()
        assert code == 0, err
        outcomes.append({r: (rec["goal_times"], rec["distance"], rec["samples"],
                             rec["trees_adopted"], rec["accuracy"],
                             [t for t, _ in rec["adoptions"]])
                         for r, rec in run.records().items()})
    assert outcomes[0] == outcomes[1]
    assert all(o[3] > 0 for o in outcomes[0].values())      # and trees did cross


def test_a_paced_run_takes_its_wall_time_and_gives_the_same_results(tmp_path, launches):
    outcomes = []
    for pace in (None, 5.0):
        args = ["-n", "2", "--map", "bands", "--mode", "exchange", "--seed", "2",
                "--time-limit", "10"] + (["--pace", str(pace)] if pace else [])
        run = launches(tmp_path / f"pace{pace}", *args)
        code, _, err = run.wait()
        assert code == 0, err
        records = run.records()
        if pace:
            assert all(r["wall_time"] >= 10.0 / pace for r in records.values())
        outcomes.append({i: (r["distance"], r["samples"], r["accuracy"])
                         for i, r in records.items()})
    assert outcomes[0] == outcomes[1]


@pytest.fixture
def small_disk(tmp_path):
    """A 4 MB tmpfs, unmounted afterwards (needs root and a kernel that lets it mount)."""
    mount = tmp_path / "small"
    mount.mkdir()
    made = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=4m", "tmpfs", str(mount)],
                          capture_output=True, text=True)
    if made.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {made.stderr.strip() or made.returncode}")
    yield mount
    subprocess.run(["umount", "-l", str(mount)], capture_output=True)


def _fill(folder: Path) -> None:
    """Write a file in ``folder`` until its disk is full."""
    with contextlib.suppress(OSError), open(folder / "filler", "wb") as f:
        while True:
            f.write(b"\0" * 65536)
            f.flush()


def test_a_full_disk_is_one_line_from_the_launcher_and_leaves_no_tmp(small_disk, launches):
    run = launches(small_disk / "run", "-n", "1", "--map", "islands", "--mode", "solo",
                   "--seed", "1", "--time-limit", "600")
    run.wait_for(0, sim_time=5.0)                    # a forest checkpoint is on the disk
    _fill(small_disk)
    code, out, err = run.wait(timeout=60)
    print(f"\nFIGURES full disk: exit code {code}; {err.strip().splitlines()[-1]}")
    assert code == 1
    failed = [line for line in err.splitlines() if line.startswith("robot0 failed")]
    assert len(failed) == 1, err
    assert "(crashed, exit code 1): " in failed[0] and "No space left on device" in failed[0]
    assert f"{run.out}/robot0." in failed[0]           # it names the file it could not write
    assert not list(run.out.glob("*.tmp"))
    assert "Traceback" not in (run.out / "robot0.log").read_text()
    # and a launch that cannot even write its own files says so in one line
    again = launches(small_disk / "run2", "-n", "1", "--time-limit", "10")
    code, out, err = again.wait(timeout=60)
    assert code == 1 and err.strip().count("\n") == 0, err
    assert err.startswith("swarm: error: ") and "No space left on device" in err
    assert not list(again.out.glob("*.tmp"))


def _radio_run(launches, out: Path, *radio: str, seed: str = "1") -> dict[int, dict]:
    run = launches(out, "-n", "3", "--map", "bands", "--mode", "exchange", "--seed", seed,
                   "--time-limit", "30", *radio)
    code, _, err = run.wait(timeout=600)
    assert code == 0, err
    return run.records()


@pytest.mark.timeout(900)
def test_a_radio_of_range_0_or_that_loses_every_bundle_adopts_nothing(tmp_path, launches):
    """Trees are sent, and the radio hears none of them: no tree taken, none adopted."""
    for name, radio, verdict in (("deaf", ("--comm-range", "0"), "out_of_range"),
                                 ("lossy", ("--message-loss", "1"), "lost")):
        records = _radio_run(launches, tmp_path / name, *radio)
        for robot, record in records.items():
            assert record["trees_sent"] > 0, (name, robot)
            assert record["trees_received"] == record["trees_adopted"] == 0, (name, robot)
            assert record["radio"]["heard"] == 0 and record["radio"][verdict] > 0, (name, robot)
        expected = {"comm_range": 0.0, "message_loss": 0.0} if name == "deaf" else {
            "comm_range": None, "message_loss": 1.0}
        assert {k: records[0]["radio"][k] for k in expected} == expected


@pytest.mark.timeout(900)
def test_a_limited_lossy_radio_hears_near_peers_and_repeats_with_its_seed(tmp_path, launches):
    """Range 24 m and half the bundles heard lost, from a TOML config, run twice: robots hear some
    bundles (once near) and not others (far, or lost), and both runs give the same records."""
    config = tmp_path / "radio.toml"
    config.write_text("[agent]\ncomm_range = 24.0\nmessage_loss = 0.5\n")
    runs = [_radio_run(launches, tmp_path / f"run{k}", "--config", str(config))
            for k in range(2)]
    wall = ("wall_time", "adoptions", "network", "peers", "max_lag")  # timing, not results
    same = [{r: {k: v for k, v in rec.items() if k not in wall} for r, rec in run.items()}
            for run in runs]
    assert same[0] == same[1]
    for run in runs[1:]:
        assert {r: [t for t, _ in rec["adoptions"]] for r, rec in run.items()} == {
            r: [t for t, _ in rec["adoptions"]] for r, rec in runs[0].items()}
    total = {v: sum(rec["radio"][v] for rec in runs[0].values())
             for v in ("heard", "out_of_range", "lost")}
    assert all(total.values()), total
    assert sum(rec["trees_received"] for rec in runs[0].values()) == total["heard"]


@pytest.mark.timeout(900)
def test_with_a_fanout_of_one_each_robot_hears_every_peer_in_turn_and_repeats_with_its_seed(
        tmp_path, launches):
    """Five robots, each bundle sent to one peer, the next round the ring at every share
    instant, run twice (the second time beside two busy processes): each robot takes one
    bundle an instant, from every other robot in turn, and both runs give the same records."""
    runs = []
    for k in range(2):
        with busy(2 * k):
            run = launches(tmp_path / f"run{k}", "-n", "5", "--map", "bands", "--mode",
                           "exchange", "--seed", "2", "--time-limit", "30", "--fanout", "1")
            code, _, err = run.wait(timeout=600)
        assert code == 0, err
        runs.append(run.records())
    wall = ("wall_time", "adoptions", "network", "peers", "max_lag")  # timing, not results
    same = [{r: {k: v for k, v in rec.items() if k not in wall} for r, rec in run.items()}
            for run in runs]
    assert same[0] == same[1]
    for robot, record in runs[0].items():
        assert record["radio"]["fanout"] == 1 and record["determinism"]["kept"], robot
        assert record["max_lag"] <= AgentConfig().lag_bound + 1e-9
        senders = {peer: seen["received"] for peer, seen in record["peers"].items()}
        assert set(senders) == {f"robot{i}" for i in range(5)} - {f"robot{robot}"}, senders
        assert all(senders.values()), senders  # every peer heard, each in its turn
        bundles = record["radio"]["heard"] + record["radio"]["not_sent_here"]
        assert bundles <= (30 / AgentConfig().share_period + 4) * AgentConfig().share_trees, (
            record["radio"])  # one bundle an instant
