"""`swarm experiment`: its trial records, statistics, plots, resumption, and the claim that the
references (blind, oracle) do not depend on the seed."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from swarm import experiment, report
from swarm.agent.loop import Agent, robot_seeds
from swarm.config import AgentConfig
from swarm.world.maps import load_map
from swarm.world.world import World


@pytest.mark.parametrize("mode", ["blind", "oracle"])
def test_references_do_not_depend_on_the_seed(mode):
    world_map = load_map("islands")
    runs = []
    for seed in (0, 7):
        cfg = AgentConfig(map="islands", robot=2, mode=mode, seed=seed, time_limit=120)
        record = Agent(cfg, World(world_map, 2, seed=robot_seeds(seed, 2)[0])).run()
        runs.append((record.goal_times, record.distance, record.sim_time))
    assert runs[0] == runs[1]


def robot(goal_times, status="finished"):
    return {"robot": 0, "status": status, "finished": status == "finished",
            "goal_times": goal_times, "accuracy": [[0.0, 0.5], [goal_times[-1] if goal_times
                                                              else 10.0, 0.8]]}


def test_reduce_trial_takes_the_last_robot_and_counts_failures():
    trial = {"map": "bands", "robots": 2, "mode": "solo", "trial": 0, "seed": 0}
    ok = experiment.reduce_trial(trial, 0, [robot([5.0, 40.0]), robot([9.0, 60.0])], 300.0)
    assert ok["status"] == "ok" and ok["finished"]
    assert ok["exploration_time"] == 60.0 and ok["mean_robot_time"] == 50.0
    late = experiment.reduce_trial(trial, 0, [robot([5.0, 40.0]), robot([9.0], "time_limit")],
                                   300.0)
    assert late["status"] == "ok" and not late["finished"] and late["exploration_time"] == 300.0
    crashed = experiment.reduce_trial(trial, 1, [robot([5.0]), robot([], "crashed")], 300.0)
    assert crashed["status"] == "failed" and "robot0: crashed" in crashed["reason"]


def synthetic(mode, times, name="bands", n=2):
    return [{"map": name, "robots": n, "mode": mode, "trial": k, "status": "ok",
             "finished": True, "exploration_time": t, "mean_robot_time": t * 0.8,
             "accuracy": [[[0.0, 0.6], [t, 0.9 if mode != "solo" else 0.8]]]}
            for k, t in enumerate(times)]


def test_statistics_table_and_plots(tmp_path):
    rng = np.random.default_rng(0)
    solo = list(200 + 10 * rng.standard_normal(25))
    exchange = list(150 + 10 * rng.standard_normal(25))
    records = (synthetic("solo", solo) + synthetic("exchange", exchange)
               + synthetic("oracle", [100.0]) + synthetic("blind", [300.0]))
    records.append({**records[0], "trial": 99, "status": "failed", "reason": "robot1: crashed"})
    (row,) = report.comparisons(records)
    mean, half = report.mean_ci(solo)
    assert row["solo"]["mean"] == pytest.approx(np.mean(solo)) == pytest.approx(mean)
    assert half == pytest.approx(2.064 * np.std(solo, ddof=1) / 5, rel=1e-3)   # t(24) = 2.064
    assert row["solo"]["failed"] == 1 and row["solo"]["trials"] == 26
    assert row["reduction"] == pytest.approx(1 - np.mean(exchange) / np.mean(solo))
    assert row["p"] < 1e-6
    assert row["gap_closed"] == pytest.approx((np.mean(solo) - np.mean(exchange))
                                              / (np.mean(solo) - 100.0))
    low, high = row["gap_closed_ci"]
    assert 0.35 < low < row["gap_closed"] < high < 0.65        # se of the share about 0.04
    assert report.gap_interval(solo, exchange, [100.0]) == (low, high)
    same = report.gap_interval(solo, solo[::-1], [100.0])
    assert same[0] < 0 < same[1]
    reversed_p = report.comparisons(synthetic("solo", exchange) + synthetic("exchange", solo))
    assert reversed_p[0]["p"] > 0.99
    text = report.write(records, tmp_path)
    assert "| bands | 2 |" in text and "solo 26 (1, 0)" in text
    assert f"{100 * row['gap_closed']:.0f}% ({100 * low:.0f} to {100 * high:.0f}%)" in text
    assert (tmp_path / "summary.md").read_text().strip().endswith(text.splitlines()[-1])
    for png in ("times.png", "learning.png"):
        assert (tmp_path / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_plots_say_what_they_show_with_n_and_robot_counts_and_legends_off_the_data(tmp_path):
    from PIL import Image

    records = [r for name in ("bands", "islands") for n in (2, 3)
               for mode, times in (("solo", [200.0, 210.0, 190.0]), ("exchange", [150.0, 160.0]),
                                   ("oracle", [100.0]))
               for r in synthetic(mode, times, name=name, n=n)]
    times = report.times_figure(report.comparisons(records))
    cells = ["bands, 2 robots", "bands, 3 robots", "islands, 2 robots", "islands, 3 robots"]
    assert sorted(ax.get_title() for ax in times.axes) == cells
    caption = times.get_suptitle()
    assert "95% confidence interval" in caption and "n: trials" in caption
    labels = {t.get_text() for ax in times.axes for t in ax.texts}
    assert labels == {"n=3", "n=2", "n=1"}
    learning = report.learning_figure(records)
    assert sorted(ax.get_title().split("\n")[0] for ax in learning.axes) == cells
    assert all("trials: solo 3, exchange 2, oracle 1" in ax.get_title() for ax in learning.axes)
    assert "band: 95% confidence interval" in learning.get_suptitle()
    learning.canvas.draw()
    (legend,) = learning.legends
    box = legend.get_window_extent()
    assert [t.get_text() for t in legend.get_texts()] == ["solo", "exchange", "oracle"]
    assert not any(box.overlaps(ax.get_window_extent()) for ax in learning.axes)
    one_cell = [r for r in records if (r["map"], r["robots"]) == ("bands", 2)]
    report.write(one_cell, tmp_path)
    for png in ("times.png", "learning.png"):
        assert Image.open(tmp_path / png).width >= 1200, png


def test_two_experiments_never_share_a_swarm_id(tmp_path):
    trial = experiment.Protocol(maps=("random:3",)).trial_list()[0]
    a, b = experiment.swarm_id(trial, tmp_path / "a"), experiment.swarm_id(trial, tmp_path / "b")
    assert a != b and a == experiment.swarm_id(trial, tmp_path / "a" / ".." / "a")
    assert a.startswith("exp-random_3-2-blind-0-0-") and not set("*$/#?:") & set(a)


def test_a_real_protocol_runs_and_resumes(tmp_path):
    protocol = experiment.Protocol(maps=("bands",), robots=(2,), modes=("oracle",), trials=1,
                                   time_limit=150.0)
    records = experiment.run(protocol, tmp_path, jobs=1, echo=False)
    assert len(records) == 1 and records[0]["status"] == "ok" and records[0]["finished"]
    assert records[0]["exploration_time"] == max(r["goal_times"][-1]
                                                 for r in records[0]["per_robot"])
    again = experiment.run(protocol, tmp_path, jobs=1, echo=False)     # nothing left to run
    assert again == records
    lines = (tmp_path / "trials.jsonl").read_text().splitlines()
    assert len(lines) == 1 and json.loads(lines[0])["mode"] == "oracle"


@pytest.mark.timeout(600)
def test_the_quick_protocol_completes_and_exchange_is_no_slower_than_solo(tmp_path):
    """`swarm experiment --quick` (bands, 2 robots, 5 paired trials, real launches): every trial
    completes, and exchange reaches the goals no later than solo on average."""
    records = experiment.run(experiment.QUICK, tmp_path, jobs=2, echo=False)
    assert records and all(r["status"] == "ok" and r["finished"] for r in records)
    (row,) = report.comparisons(records)
    assert row["solo"]["trials"] == row["exchange"]["trials"] == experiment.QUICK.trials
    assert row["exchange"]["mean"] <= row["solo"]["mean"], (row["exchange"], row["solo"])


def test_a_stopped_protocol_resumes_where_it_stopped(tmp_path):
    """`swarm experiment` stopped (SIGTERM) during its second trial: the trial that ran keeps its
    line, the stopped one is not recorded, no agent is left running; run again, it runs only the
    trials not done, and the stopped trial comes out as it would have uninterrupted."""
    out = tmp_path / "exp"
    cmd = [sys.executable, "-m", "swarm", "experiment", "--maps", "bands", "--robots", "1",
           "--modes", "solo", "--trials", "3", "--time-limit", "100", "--jobs", "1",
           "--out", str(out)]
    results = out / "trials.jsonl"
    first = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                             start_new_session=True)
    try:
        end = time.monotonic() + 120
        while not (results.exists() and results.read_text().count("\n") >= 1):
            assert time.monotonic() < end and first.poll() is None, "no trial finished"
            time.sleep(0.05)
        first.send_signal(signal.SIGTERM)
        assert first.wait(timeout=60) == 130, first.stderr.read()
    finally:
        if first.poll() is None:
            os.killpg(first.pid, signal.SIGKILL)
    kept = results.read_text().splitlines()
    assert 1 <= len(kept) < 3
    for launched in out.glob("trials/*/launch.json"):      # every agent of it stopped
        for pid in json.loads(launched.read_text())["pids"].values():
            with pytest.raises(ProcessLookupError):
                os.kill(pid, 0)
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert f"3 trials, {len(kept)} already done, {3 - len(kept)} to run" in done.stdout
    lines = results.read_text().splitlines()
    assert lines[: len(kept)] == kept and len(lines) == 3
    records = [json.loads(line) for line in lines]
    assert sorted(r["trial"] for r in records) == [0, 1, 2]
    assert all(r["status"] == "ok" for r in records)
    stopped = records[len(kept)]
    protocol = experiment.Protocol(maps=("bands",), robots=(1,), modes=("solo",), trials=3,
                                   time_limit=100.0)
    alone = experiment.run_trial({k: stopped[k] for k in ("map", "robots", "mode", "trial",
                                                          "seed")}, protocol, tmp_path / "alone")
    assert [(r["goal_times"], r["samples"]) for r in alone["per_robot"]] == [
        (r["goal_times"], r["samples"]) for r in stopped["per_robot"]]


def _protocol_command(out) -> list[str]:
    return [sys.executable, "-m", "swarm", "experiment", "--maps", "bands", "--robots", "1",
            "--modes", "solo", "--trials", "3", "--time-limit", "60", "--jobs", "1",
            "--out", str(out)]


def _until(ready, what: str, timeout: float = 180.0) -> None:
    end = time.monotonic() + timeout
    while not ready():
        assert time.monotonic() < end, what
        time.sleep(0.05)


def _sim_time(path) -> float:
    try:
        return json.loads(path.read_text()).get("sim_time", 0.0)
    except (OSError, ValueError):
        return 0.0


def _ended(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return False


@pytest.mark.timeout(900)
def test_a_killed_protocol_resumes_without_losing_or_repeating_a_trial(tmp_path):
    """`swarm experiment` SIGKILLed in the middle of its second trial (whose agent sees it gone
    and stops with a final record), then a line torn as a kill in mid-append leaves it: run
    again, it runs each trial not recorded exactly once, and its records and summary are those
    of a run never stopped."""
    out = tmp_path / "killed"
    results = out / "trials.jsonl"
    first = subprocess.Popen(_protocol_command(out), stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        _until(lambda: results.exists() and results.read_text().count("\n") == 1,
               "no trial finished")
        second = out / "trials" / experiment.trial_key(experiment.Protocol(
            maps=("bands",), robots=(1,), modes=("solo",), trials=3).trial_list()[1])
        _until(lambda: _sim_time(second / "robot0.json") >= 10.0, "the second trial never ran")
        pids = json.loads((second / "launch.json").read_text())["pids"].values()
        os.kill(first.pid, signal.SIGKILL)
        first.wait(timeout=30)
        _until(lambda: all(_ended(pid) for pid in pids), "an agent outlived the experiment", 60)
    finally:
        if first.poll() is None:
            os.killpg(first.pid, signal.SIGKILL)
    assert json.loads((second / "robot0.json").read_text())["status"] == "terminated"
    kept = results.read_text().splitlines()
    assert len(kept) == 1
    with results.open("a") as f:
        f.write('{"map": "bands", "robots": 1, "mo')             # torn by a kill mid-append
    done = subprocess.run(_protocol_command(out), capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    assert "3 trials, 1 already done, 2 to run" in done.stdout
    lines = results.read_text().splitlines()
    assert lines[0] == kept[0] and len(lines) == 3
    whole = subprocess.run(_protocol_command(tmp_path / "whole"), capture_output=True,
                           text=True, timeout=600)
    assert whole.returncode == 0, whole.stderr

    def results_of(folder):
        records = experiment.load(folder / "trials.jsonl")
        return sorted(({k: v for k, v in r.items() if k != "wall_time"} for r in records),
                      key=lambda r: r["trial"])

    resumed, uninterrupted = results_of(out), results_of(tmp_path / "whole")
    assert [r["trial"] for r in resumed] == [0, 1, 2]
    assert resumed == uninterrupted

    def table(folder):   # summary.md less its first line, the command (it names the folder)
        return (folder / "summary.md").read_text().split("\n", 2)[2]

    assert table(out) == table(tmp_path / "whole")


def test_a_family_of_maps_is_pooled_paired_by_trial(tmp_path):
    """random:0-4 x 2 and 3 robots: the pooled reduction is the geometric mean of the paired
    ratios, the pooled gap sums the maps' gaps, and a map where exchange is slower is counted."""
    from PIL import Image

    rng = np.random.default_rng(1)
    records, ratios, closed, gaps = [], [], 0.0, 0.0
    for k in (0, 1, 2, 3, 10):                       # random:10 sorts after random:3
        for n in (2, 3):
            solo = 200 + 20 * rng.standard_normal(6)
            factor = 1.1 if (k, n) == (3, 2) else 0.8
            exchange = solo * factor * (1 + 0.05 * rng.standard_normal(6))
            records += (synthetic("solo", list(solo), f"random:{k}", n)
                        + synthetic("exchange", list(exchange), f"random:{k}", n)
                        + synthetic("oracle", [120.0], f"random:{k}", n))
            ratios += list(exchange / solo)
            closed += solo.mean() - exchange.mean()
            gaps += solo.mean() - 120.0
    records += synthetic("solo", [200.0, 210.0]) + synthetic("exchange", [150.0, 160.0])
    rows = report.comparisons(records)
    assert list(dict.fromkeys(r["map"] for r in rows)) == [
        "bands", "random:0", "random:1", "random:2", "random:3", "random:10"]
    pools = report.pooled(records, rows)
    assert [(p["family"], p["robots"]) for p in pools] == [("random", 2), ("random", 3),
                                                           ("random", None)]
    two, three, both = pools
    assert (two["maps"], two["faster"], two["pairs"]) == (5, 4, 30)
    assert (three["faster"], both["cells"], both["pairs"]) == (5, 10, 60)
    assert both["reduction"] == pytest.approx(1 - np.exp(np.mean(np.log(ratios))))
    low, high = both["reduction_ci"]
    assert low < both["reduction"] < high and both["p"] < 1e-6
    assert both["gap_closed"] == pytest.approx(closed / gaps)
    assert both["gap_closed_ci"][0] < both["gap_closed"] < both["gap_closed_ci"][1]
    text = report.write(records, tmp_path)
    assert "| random | all | 5 | 9 of 10 | 60 |" in text
    assert f"{100 * both['gap_closed']:.0f}% (" in text.splitlines()[-1]
    assert Image.open(tmp_path / "family.png").width >= 1200
    figure = report.family_figure(rows, pools)
    titles = [ax.get_title() for ax in figure.axes]
    assert "random, 2 robots: 4 of 5 maps faster" in titles[0]
    labels = [t.get_text() for t in figure.axes[0].get_xticklabels()]
    assert labels == ["0", "1", "2", "3", "10"]
    one_map = [r for r in records if r["map"] in ("random:0", "bands")]
    assert report.pooled(one_map, report.comparisons(one_map)) == []
    report.write(one_map, tmp_path)
    assert not (tmp_path / "family.png").exists()
