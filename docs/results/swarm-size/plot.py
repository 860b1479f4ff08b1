"""The swarm-size result: exploration time and the exchange gain against N, with and without a
radio range, from two experiments' trials.jsonl (solo + exchange with an unlimited radio, and
exchange with a 10 m radio). Writes summary.md and swarm-size.png beside this file.

    .venv/bin/python docs/results/swarm-size/plot.py
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from scipy import stats  # noqa: E402

HERE = Path(__file__).parent
SERIES = (("solo", "unlimited.jsonl", "solo", "tab:blue"),
          ("exchange, unlimited radio", "unlimited.jsonl", "exchange", "tab:orange"),
          ("exchange, 10 m radio", "radio-10m.jsonl", "exchange", "tab:green"))


def robot_times(trial: dict, limit: float) -> list[float]:
    """Each robot's time to its last goal (the time limit if it did not reach all of them)."""
    return [r["goal_times"][-1] if r["status"] == "finished" else limit
            for r in trial["per_robot"]]


def mean_ci(values: list[float]) -> tuple[float, float]:
    """Mean and the half-width of its 95% confidence interval (Student t; 0 for one value)."""
    n = len(values)
    mean = sum(values) / n
    if n < 2:
        return mean, 0.0
    sd = math.sqrt(sum((v - mean) ** 2 for v in values) / (n - 1))
    return mean, stats.t.ppf(0.975, n - 1) * sd / math.sqrt(n)


def load() -> dict[str, dict[int, dict]]:
    """Per series and N, the robots of all its trials pooled (exploration time: the mean of
    the trials')."""
    limit = json.loads((HERE / "protocol.json").read_text())["time_limit"]
    out: dict[str, dict[int, dict]] = {}
    for name, file, mode, _ in SERIES:
        rows = [json.loads(line) for line in (HERE / file).read_text().splitlines() if line]
        trials: dict[int, list[dict]] = {}
        for t in rows:
            if t["mode"] == mode and t["status"] == "ok":
                trials.setdefault(t["robots"], []).append(t)
        out[name] = {}
        for n, ts in trials.items():
            times = [v for t in ts for v in robot_times(t, limit)]
            goals = [len(r["goal_times"]) for t in ts for r in t["per_robot"]]
            accuracy = [a[-1][1] for t in ts for a in t["accuracy"] if a]
            out[name][n] = {
                "exploration": sum(t["exploration_time"] for t in ts) / len(ts),
                "robot_time": mean_ci(times), "goals": mean_ci(goals),
                "accuracy": mean_ci(accuracy), "n": len(times), "trials": len(ts),
                "adopted": sum(r["trees_adopted"] for t in ts for r in t["per_robot"])
                / len(times)}
    return out


def draw_series(axes, data: dict[str, dict[int, dict]], sizes: list[int]) -> None:
    """Each series' robot time and exploration time, accuracy, and exchange gain over solo."""
    solo = data["solo"]
    for name, _, _, colour in SERIES:
        d = data[name]
        ns = [n for n in sizes if n in d]
        for ax, key in ((axes[0], "robot_time"), (axes[1], "accuracy")):
            ax.errorbar(ns, [d[n][key][0] for n in ns], yerr=[d[n][key][1] for n in ns],
                        marker="o", capsize=4, color=colour, label=name)
        axes[0].plot(ns, [d[n]["exploration"] for n in ns], ls=":", marker="x", color=colour)
        if name != "solo":
            gain = [100 * (solo[n]["robot_time"][0] - d[n]["robot_time"][0])
                    / solo[n]["robot_time"][0] for n in ns if n in solo]
            axes[2].plot([n for n in ns if n in solo], gain, marker="o", color=colour,
                         label=name)


def label_axes(axes, sizes: list[int]) -> None:
    for n in sizes:
        axes[0].annotate(f"n={n}", (n, 5), ha="center", fontsize=8, color="grey",
                         xycoords=("data", "axes points"))
    axes[0].set(title="time to the last goal (s): mean over robots (solid, 95% CI)\n"
                "and exploration time, the slowest robot (dotted)",
                ylabel="sim seconds (150 = time limit)")
    axes[1].set(title="belief accuracy at the end: mean over robots (95% CI)",
                ylabel="share of cells believed right")
    axes[2].set(title="exchange gain: solo's mean robot time minus exchange's,\n"
                "in % of solo's", ylabel="%")
    axes[0].set_ylim(0, 165)  # N = 2: the 95% CI of 2 robots (1 degree of freedom) runs off it
    axes[1].set_ylim(0.45, 0.9)
    axes[2].axhline(0, color="black", lw=0.8)
    for ax in axes:
        ax.set_xscale("log", base=2)
        ax.set_xticks(sizes, [str(n) for n in sizes])
        ax.set_xlabel("robots in the swarm (N)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="best")


def plot(data: dict[str, dict[int, dict]], sizes: list[int]) -> None:
    fig, axes = plt.subplots(1, 3, figsize=(16, 5.2), dpi=100)
    draw_series(axes, data, sizes)
    label_axes(axes, sizes)
    protocol = json.loads((HERE / "protocol.json").read_text())
    trials = protocol["trials"]
    fig.suptitle(f"bands map, {trials} trial{'s' if trials > 1 else ''} (seeds {protocol['seed']} "
                 f"to {protocol['seed'] + trials - 1}) per N and mode, "
                 f"{protocol['time_limit']:g} sim s limit; n per point = N robots x {trials}; "
                 "error bars: 95% CI of the mean over those robots (Student t)", fontsize=10)
    fig.tight_layout()
    fig.savefig(HERE / "swarm-size.png")


def summary(data: dict[str, dict[int, dict]], sizes: list[int]) -> list[str]:
    """The markdown table: one row per N and series."""
    lines = ["| N | mode | exploration time (s) | mean robot time (s, 95% CI) | goals per robot "
             "| final accuracy | trees adopted per robot |", "|---|---|---|---|---|---|---|"]
    for n in sizes:
        for name, *_ in SERIES:
            if n in data[name]:
                d = data[name][n]
                lines.append(f"| {n} | {name} | {d['exploration']:.1f} | "
                             f"{d['robot_time'][0]:.1f} ± {d['robot_time'][1]:.1f} | "
                             f"{d['goals'][0]:.2f} | {d['accuracy'][0]:.3f} | "
                             f"{d['adopted']:.1f} |")
    return lines


def main() -> None:
    data = load()
    sizes = sorted(set().union(*(d.keys() for d in data.values())))
    plot(data, sizes)
    lines = summary(data, sizes)
    (HERE / "summary.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
