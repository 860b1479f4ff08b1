"""Statistics, table and figures of an experiment's trial records (scipy and matplotlib).

Per map and robot count: mean exploration time with its 95% confidence interval (Student t) for
each mode; exchange against solo as relative reduction, a one-sided Mann-Whitney U test (is
exchange faster?), and the share of the solo-to-oracle gap that exchange closes, with a 95%
percentile bootstrap interval (the trials of each mode resampled, from a fixed seed).
"""

from __future__ import annotations

import math
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from swarm.config import MODES
from swarm.files import write_atomic

MODE_COLOUR = {"blind": "#9e9e9e", "solo": "#4c72b0", "exchange": "#dd8452", "oracle": "#55a868"}
BOOTSTRAP = 10_000


def require_extras():
    """scipy.stats, once scipy and matplotlib (the ``experiment`` extras) are known to import."""
    try:
        import matplotlib
        import scipy.stats
    except ImportError as exc:
        raise RuntimeError(f"swarm experiment needs scipy and matplotlib ({exc}): "
                           "pip install -e '.[experiment]'") from None
    matplotlib.use("Agg")
    return scipy.stats


def mean_ci(values: list[float]) -> tuple[float, float]:
    """Mean and half-width of its 95% confidence interval (0 for one value)."""
    stats = require_extras()
    x = np.asarray(values, dtype=float)
    if len(x) == 0:
        return math.nan, math.nan
    if len(x) == 1:
        return float(x[0]), 0.0
    half = stats.t.ppf(0.975, len(x) - 1) * x.std(ddof=1) / math.sqrt(len(x))
    return float(x.mean()), float(half)


def comparisons(records: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per map and robot count with every mode's figures and exchange vs solo."""
    stats = require_extras()
    groups: dict[tuple[str, int], dict[str, list[dict]]] = defaultdict(lambda: defaultdict(list))
    for r in records:
        groups[(r["map"], r["robots"])][r["mode"]].append(r)
    rows = []
    for (name, n), by_mode in sorted(groups.items()):
        row: dict[str, Any] = {"map": name, "robots": n}
        for mode, trials in by_mode.items():
            ok = [t for t in trials if t["status"] == "ok"]
            times = [t["exploration_time"] for t in ok]
            mean, half = mean_ci(times)
            row[mode] = {"trials": len(trials), "failed": len(trials) - len(ok),
                         "unfinished": sum(not t["finished"] for t in ok), "mean": mean,
                         "ci": half, "per_robot": mean_ci([t["mean_robot_time"] for t in ok])[0],
                         "times": times}
        solo, exchange = row.get("solo"), row.get("exchange")
        if solo and exchange and solo["times"] and exchange["times"]:
            row["reduction"] = 1.0 - exchange["mean"] / solo["mean"]
            if len(solo["times"]) > 1 and len(exchange["times"]) > 1:
                row["p"] = float(stats.mannwhitneyu(exchange["times"], solo["times"],
                                                    alternative="less").pvalue)
            oracle = row.get("oracle")
            if oracle and oracle["times"] and solo["mean"] > oracle["mean"]:
                row["gap_closed"] = ((solo["mean"] - exchange["mean"])
                                     / (solo["mean"] - oracle["mean"]))
                row["gap_closed_ci"] = gap_interval(solo["times"], exchange["times"],
                                                    oracle["times"])
        rows.append(row)
    return rows


def gap_interval(solo: list[float], exchange: list[float], oracle: list[float],
                 seed: int = 0) -> tuple[float, float]:
    """95% percentile bootstrap interval of the share of the solo-to-oracle gap that exchange
    closes: each mode's trials resampled with replacement; resamples where solo is no slower
    than oracle have no gap and count as closing none of it."""
    rng = np.random.default_rng(seed)

    def means(times: list[float]) -> np.ndarray:
        x = np.asarray(times, dtype=float)
        return x[rng.integers(len(x), size=(BOOTSTRAP, len(x)))].mean(axis=1)

    s, e, o = means(solo), means(exchange), means(oracle)
    gap = s - o
    share = np.divide(s - e, gap, out=np.zeros(BOOTSTRAP), where=gap > 0)
    low, high = np.percentile(share, [2.5, 97.5])
    return float(low), float(high)


def table(rows: list[dict[str, Any]]) -> str:
    """The summary as Markdown."""
    modes = [m for m in MODES if any(m in r for r in rows)]
    head = ["map", "robots", *[f"{m} (s)" for m in modes], "exchange vs solo",
            "p (Mann-Whitney U)", "gap to oracle closed (95% CI)", "trials (failed, unfinished)"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        cells = [r["map"], str(r["robots"])]
        for m in modes:
            v = r.get(m)
            cells.append(f"{v['mean']:.1f} ± {v['ci']:.1f}" if v and v["times"] else "-")
        cells.append(f"{-100 * r['reduction']:+.1f}%" if "reduction" in r else "-")
        cells.append(f"{r['p']:.2g}" if "p" in r else "-")
        if "gap_closed" in r:
            low, high = r["gap_closed_ci"]
            cells.append(f"{100 * r['gap_closed']:.0f}% ({100 * low:.0f} to {100 * high:.0f}%)")
        else:
            cells.append("-")
        cells.append(", ".join(f"{m} {r[m]['trials']} ({r[m]['failed']}, {r[m]['unfinished']})"
                               for m in modes if m in r))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def plot_times(rows: list[dict[str, Any]], path: Path) -> None:
    """Mean exploration time per mode, map and robot count, with 95% intervals (cf. Figure 3)."""
    require_extras()
    import matplotlib.pyplot as plt

    maps = sorted({r["map"] for r in rows})
    fig, axes = plt.subplots(1, len(maps), figsize=(4.2 * len(maps), 3.8), squeeze=False,
                             sharey=True)
    for ax, name in zip(axes[0], maps):
        sub = [r for r in rows if r["map"] == name]
        modes = [m for m in MODES if any(m in r for r in sub)]
        width = 0.8 / max(len(modes), 1)
        for i, mode in enumerate(modes):
            xs = [j + (i - (len(modes) - 1) / 2) * width for j in range(len(sub))]
            ys = [r[mode]["mean"] if mode in r else np.nan for r in sub]
            es = [r[mode]["ci"] if mode in r else 0 for r in sub]
            ax.bar(xs, ys, width, yerr=es, capsize=3, label=mode, color=MODE_COLOUR[mode])
        ax.set_xticks(range(len(sub)), [f"{r['robots']} robots" for r in sub])
        ax.set_title(name)
        ax.grid(axis="y", alpha=0.3)
    axes[0][0].set_ylabel("exploration time (sim s)")
    axes[0][-1].legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_learning(records: list[dict[str, Any]], path: Path, step: float = 5.0) -> None:
    """Belief accuracy over sim time, mean over trials and robots, by mode and map."""
    require_extras()
    import matplotlib.pyplot as plt

    maps = sorted({r["map"] for r in records})
    fig, axes = plt.subplots(1, len(maps), figsize=(4.2 * len(maps), 3.4), squeeze=False,
                             sharey=True)
    for ax, name in zip(axes[0], maps):
        for mode in MODES:
            curves = [c for r in records if r["map"] == name and r["mode"] == mode
                      and r["status"] == "ok" for c in r["accuracy"] if c]
            if not curves:
                continue
            end = max(c[-1][0] for c in curves)
            grid = np.arange(0.0, end + step, step)
            values = np.array([_hold(c, grid) for c in curves])
            ax.plot(grid, values.mean(axis=0), label=mode, color=MODE_COLOUR[mode])
        ax.set_title(name)
        ax.set_xlabel("sim time (s)")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("belief accuracy (share of cells)")
    axes[0][-1].legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _hold(curve: list[list[float]], grid: np.ndarray) -> np.ndarray:
    """A robot's accuracy at each grid time: its last value at or before it (held after it ends)."""
    times = np.array([p[0] for p in curve])
    values = np.array([p[1] for p in curve])
    index = np.clip(np.searchsorted(times, grid, side="right") - 1, 0, len(values) - 1)
    return values[index]


def write(records: list[dict[str, Any]], out: Path, header: str = "") -> str:
    """Write summary.md, times.png and learning.png into ``out``; returns the table."""
    rows = comparisons(records)
    text = table(rows)
    write_atomic(out / "summary.md", ((header + "\n\n" if header else "") + text + "\n").encode())
    plot_times(rows, out / "times.png")
    plot_learning(records, out / "learning.png")
    return text
