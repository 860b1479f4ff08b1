"""Bad input, each case a real `swarm` subprocess: refused in one line on stderr, exit code 2,
no traceback, no Rust source path, and before any work starts (no record, no trial written).

The table of every case with its line is printed (run with ``-s``) and, with
``BAD_INPUT_TABLE=FILE``, written to FILE.
"""

from __future__ import annotations

import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from swarm.agent import checkpoint
from swarm.agent.forest import EvolutionaryForest
from swarm.agent.loop import Agent
from swarm.config import ROBOT_FOREST, AgentConfig
from swarm.world.maps import load_map
from swarm.world.world import World

pytestmark = pytest.mark.timeout(300)

TOML = {
    "k-many.toml": '[forest]\nk = "many"\n',
    "k-negative.toml": "[forest]\nk = -3\n",
    "k-too-big.toml": "[forest]\nk = 25\n",
    "rate-high.toml": "[forest]\nfitness_rate = 1.5\n",
    "unknown-param.toml": "[forest]\ndepth = 3\n",
    "range-negative.toml": "[agent]\ncomm_range = -1.0\n",
    "loss-high.toml": "[agent]\nmessage_loss = 1.5\n",
}
SOLO = ["--mode", "solo", "--time-limit", "10"]

#: (what, argv): every argv runs in a folder prepared by ``prepare``
CASES = [
    ("negative seed", ["launch", "--seed", "-1"]),
    ("negative seed (experiment)", ["experiment", "--seed", "-1", "--out", "exp"]),
    ('[forest] k = "many"', ["launch", "--config", "k-many.toml"]),
    ("[forest] k = -3", ["launch", "--config", "k-negative.toml"]),
    ("[forest] k = 25 (not < n_trees)", ["launch", "--config", "k-too-big.toml"]),
    ("[forest] fitness_rate = 1.5", ["agent", "--config", "rate-high.toml"]),
    ("[forest] an unknown key", ["launch", "--config", "unknown-param.toml"]),
    ("[agent] comm_range = -1", ["launch", "--config", "range-negative.toml"]),
    ("[agent] message_loss = 1.5", ["agent", "--config", "loss-high.toml"]),
    ("--comm-range nan", ["launch", "--comm-range", "nan"]),
    ("[agent] comm_range = -1 (experiment)", ["experiment", "--config", "range-negative.toml",
                                              "--out", "exp"]),
    ("[forest] k = -3 (experiment)", ["experiment", "--config", "k-negative.toml", "--out",
                                      "exp"]),
    ("--out under a regular file", ["launch", "--out", "a-file/run"]),
    ("--out is a regular file", ["agent", "--mode", "solo", "--out", "a-file"]),
    ("--out on a read-only path", ["launch", "--out", "read-only/run"]),
    ("--out on a read-only path (experiment)", ["experiment", "--out", "read-only/exp"]),
    ("--rerun under a regular file", ["launch", "--rerun", "a-file/all.rrd"]),
    ("--rerun on a read-only path", ["launch", "--rerun", "read-only/all.rrd"]),
    ("--rerun is a folder", ["agent", "--rerun", "a-folder", *SOLO]),
    ("--swarm-id bad/id", ["launch", "--swarm-id", "bad/id"]),
    ("--swarm-id bad/id (agent)", ["agent", "--swarm-id", "bad/id"]),
    ("agent --connect garbage", ["agent", "--connect", "garbage"]),
    ("agent --listen garbage", ["agent", "--listen", "garbage"]),
    ("agent --zenoh-config missing", ["agent", "--zenoh-config", "missing.json5"]),
    ("agent --expect-peers -1", ["agent", "--expect-peers", "-1"]),
    ("agent --robot 64", ["agent", "--robot", "64"]),
    ("launch --pace -1", ["launch", "--pace", "-1"]),
    ("launch --time-limit nan", ["launch", "--time-limit", "nan"]),
    ("launch --max-restarts 0", ["launch", "--restart", "on-failure", "--max-restarts", "0"]),
    ("map show --scale -3", ["map", "show", "bands", "--scale", "-3", "--out", "m.png"]),
    ("map show --scale 0", ["map", "show", "bands", "--scale", "0", "--out", "m.png"]),
    ("router --listen garbage", ["router", "--listen", "garbage"]),
    ("router --listen bad port", ["router", "--listen", "tcp/127.0.0.1:99999"]),
    ("experiment without its extras", ["experiment", "--quick", "--out", "exp"]),
    ("agent --resume, no checkpoint", ["agent", "--resume", "--out", "empty", *SOLO]),
    ("launch --resume, no checkpoint", ["launch", "--resume", "--out", "empty", *SOLO]),
    ("--resume: checkpoint cut in half", ["agent", "--resume", "--out", "cut", *SOLO]),
    ("--resume: checkpoint of random bytes", ["agent", "--resume", "--out", "random", *SOLO]),
    ("--resume: 16 bytes flipped", ["agent", "--resume", "--out", "flipped", *SOLO]),
    ("--resume: header's version changed", ["agent", "--resume", "--out", "version", *SOLO]),
    ("--resume: wrong shape (no 'rng')", ["agent", "--resume", "--out", "no-rng", *SOLO]),
    ("--resume: another run's checkpoint", ["agent", "--resume", "--out", "other", "--seed", "7",
                                            *SOLO]),
    ("--resume: wrong shape (reservoir)", ["launch", "--resume", "--out", "reservoir", "-n",
                                           "1", *SOLO]),
]


def _robot_state() -> dict:
    """The checkpoint of a real solo robot 0 on bands whose forest has learned a little."""
    rng = np.random.default_rng(0)
    X, y = rng.random((60, 4)), rng.choice([1.0, 0.5, 0.1], 60)
    robot = Agent(AgentConfig(map="bands", mode="solo"), World(load_map("bands"), start=0))
    robot.forest = EvolutionaryForest(seed=1, **ROBOT_FOREST).learn_many(X, y)
    return robot.state_dict()


def _checkpoints(root: Path) -> None:
    """One folder per damaged checkpoint of robot 0."""
    state = _robot_state()
    good = root / "good.ckpt"
    checkpoint.save(good, state)
    data = good.read_bytes()
    flipped = bytearray(data)
    for i in np.random.default_rng(1).choice(np.arange(60, len(data)), 16, replace=False):
        flipped[i] ^= 0xFF
    version = bytearray(data)
    version[9] ^= 0x01                               # the format version's low byte
    damaged = {"cut": data[: len(data) // 2], "flipped": bytes(flipped),
               "random": np.random.default_rng(2).bytes(len(data)), "version": bytes(version)}
    for name, content in damaged.items():
        (root / name).mkdir()
        (root / name / "robot0.ckpt").write_bytes(content)
    forest = state["forest"]
    no_rng = {**state, "forest": {k: v for k, v in forest.items() if k != "rng"}}
    small = {**state, "forest": {**forest, "res_X": forest["res_X"][:, :7]}}
    for name, wrong in (("no-rng", no_rng), ("reservoir", small), ("other", state)):
        (root / name).mkdir()
        checkpoint.save(root / name / "robot0.ckpt", wrong)


def _read_only(path: Path) -> None:
    """A folder nothing can be written in: a read-only tmpfs as root, else mode 0555."""
    path.mkdir()
    if os.geteuid() == 0:
        made = subprocess.run(["mount", "-t", "tmpfs", "-o", "ro,size=64k", "tmpfs", str(path)],
                              capture_output=True, text=True)
        if made.returncode != 0:
            pytest.skip(f"root, but cannot mount a read-only tmpfs: {made.stderr.strip()}")
    else:
        path.chmod(0o555)


@pytest.fixture
def workdir(tmp_path):
    for name, text in TOML.items():
        (tmp_path / name).write_text(text)
    (tmp_path / "a-file").write_text("a regular file\n")
    (tmp_path / "a-folder").mkdir()
    (tmp_path / "empty").mkdir()
    _checkpoints(tmp_path)
    _read_only(tmp_path / "read-only")
    hidden = tmp_path / "hidden"                      # `experiment` without its extras
    for package in ("scipy", "matplotlib"):
        (hidden / package).mkdir(parents=True)
        (hidden / package / "__init__.py").write_text(
            f"raise ImportError(\"No module named '{package}' (hidden by the test)\")\n")
    yield tmp_path
    subprocess.run(["umount", "-l", str(tmp_path / "read-only")], capture_output=True)


def _run(workdir: Path, what: str, argv: list[str]) -> dict:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [
        str(workdir / "hidden") if what.startswith("experiment without") else "",
        os.environ.get("PYTHONPATH", "")]))}
    done = subprocess.run([sys.executable, "-m", "swarm", *argv], cwd=workdir, env=env,
                          capture_output=True, text=True, timeout=120)
    return {"what": what, "argv": argv, "code": done.returncode, "out": done.stdout,
            "err": done.stderr}


def _problems(result: dict, workdir: Path) -> list[str]:
    err = result["err"]
    problems = []
    if result["code"] != 2:
        problems.append(f"exit code {result['code']}")
    if err.count("\n") != 1 or not err.endswith("\n"):
        problems.append(f"{err.count(chr(10))} lines on stderr")
    if "Traceback" in err or ".rs:" in err:
        problems.append("a traceback or a Rust source path")
    if result["out"].strip():
        problems.append(f"stdout: {result['out'][:80]!r}")
    return problems


def test_every_bad_input_is_one_line_and_exit_code_2_before_any_work(workdir):
    with ThreadPoolExecutor(max_workers=4) as pool:
        results = list(pool.map(lambda case: _run(workdir, *case), CASES))
    rows = ["| case | command | exit | the one line |", "|---|---|---|---|"]
    failures = []
    for result in results:
        line = result["err"].strip().replace("|", "\\|")
        rows.append(f"| {result['what']} | `swarm {' '.join(result['argv'])}` | "
                    f"{result['code']} | {line} |")
        problems = _problems(result, workdir)
        if problems:
            failures.append(f"{result['what']}: {'; '.join(problems)}: {result['err']!r}")
    table = "\n".join(rows)
    print("\n" + table)
    if os.environ.get("BAD_INPUT_TABLE"):
        Path(os.environ["BAD_INPUT_TABLE"]).write_text(table + "\n")
    assert not failures, "\n".join(failures)
    # nothing ran: no record, no launch, no trial anywhere under the work folder
    written = [p for p in workdir.rglob("*")
               if p.name.startswith(("robot", "launch.json", "trials.jsonl"))
               and p.suffix != ".ckpt"]
    assert not written, written
    assert not (workdir / "m.png").exists()


def test_the_refusals_name_what_was_wrong(workdir):
    """A few lines read in full: each names the value or the file."""
    said = {what: _run(workdir, what, argv)["err"] for what, argv in CASES
            if what in ("[forest] k = -3", "--resume: 16 bytes flipped", "agent --connect garbage",
                        "--resume: wrong shape (no 'rng')", "experiment without its extras",
                        "--resume: another run's checkpoint", "--out is a regular file")}
    assert said["[forest] k = -3"] == "swarm: error: forest.k: must be >= 1, got -3\n"
    assert "flipped/robot0.ckpt is corrupt: its checksum does not match" in said[
        "--resume: 16 bytes flipped"]
    assert "'garbage' is not <protocol>/<address>" in said["agent --connect garbage"]
    assert "no-rng/robot0.ckpt has the wrong shape: missing 'rng'" in said[
        "--resume: wrong shape (no 'rng')"]
    assert "needs scipy and matplotlib" in said["experiment without its extras"]
    assert "--out: cannot make folder a-file: a file is in the way" in said[
        "--out is a regular file"]
    assert ("other/robot0.ckpt has the wrong shape: it is of robot 0 on bands, solo, seed 0; "
            "this run is robot 0 on bands, solo, seed 7") in said[
                "--resume: another run's checkpoint"]
