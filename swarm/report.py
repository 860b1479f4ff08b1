"""Statistics, table and figures of an experiment's trial records (scipy and matplotlib).

Per map and robot count: mean exploration time with its 95% confidence interval (Student t) for
each mode; exchange against solo as relative reduction, a one-sided Mann-Whitney U test (is
exchange faster?), and the share of the solo-to-oracle gap that exchange closes, with a 95%
percentile bootstrap interval (the trials of each mode resampled, from a fixed seed).

Over a family of maps (``random:0-19``): the same figures pooled over its maps, per robot count
and over all counts (:func:`pooled`), and a figure of every map's effect beside the pool.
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
    for (name, n), by_mode in sorted(groups.items(), key=lambda g: (map_key(g[0][0]), g[0][1])):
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


def map_key(name: str) -> tuple[str, int]:
    """Sort key of a map name: random:2 before random:10."""
    head, _, tail = name.partition(":")
    return (head, int(tail)) if tail.isdigit() else (name, -1)


def family(name: str) -> str | None:
    """The family a map belongs to (``random`` for random:N), None for a named map."""
    head, _, tail = name.partition(":")
    return head if tail.isdigit() else None


def pooled(records: list[dict[str, Any]], rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Exchange against solo pooled over each family's maps: one row per family and robot count,
    and one over all its robot counts, for families of two or more maps.

    - ``reduction``: 1 - the geometric mean of exchange/solo over the paired trials (same map,
      robot count and trial index, hence seed), with its 95% t interval on the log ratios;
    - ``p``: one-sided Wilcoxon signed-rank test of those log ratios (is exchange faster?);
    - ``gap_closed``: the cells' solo-minus-exchange means summed over their solo-minus-oracle
      means, with a 95% percentile bootstrap interval (trials resampled within each cell);
    - ``faster``: cells (map and robot count) whose mean exchange time is below solo's.
    """
    stats = require_extras()
    times = defaultdict(dict)
    for r in records:
        if r["status"] == "ok" and r["mode"] in ("solo", "exchange"):
            times[(r["map"], r["robots"], r["trial"])][r["mode"]] = r["exploration_time"]
    out = []
    families = sorted({f for r in rows if (f := family(r["map"]))})
    for fam in families:
        members = [r for r in rows if family(r["map"]) == fam and "reduction" in r]
        if len({r["map"] for r in members}) < 2:
            continue
        counts = sorted({r["robots"] for r in members})
        for n in [*counts, None] if len(counts) > 1 else counts:
            cells = [r for r in members if n is None or r["robots"] == n]
            keys = {(r["map"], r["robots"]) for r in cells}
            ratios = np.log([t["exchange"] / t["solo"] for (m, k, _), t in sorted(times.items())
                             if (m, k) in keys and len(t) == 2])
            row: dict[str, Any] = {"family": fam, "robots": n, "maps": len({m for m, _ in keys}),
                                   "cells": len(cells),
                                   "faster": sum(r["reduction"] > 0 for r in cells),
                                   "pairs": len(ratios)}
            if len(ratios) > 1:
                mean, half = mean_ci(list(ratios))
                row["reduction"] = 1.0 - math.exp(mean)
                row["reduction_ci"] = (1.0 - math.exp(mean + half), 1.0 - math.exp(mean - half))
                row["p"] = float(stats.wilcoxon(ratios, alternative="less").pvalue)
            with_oracle = [r for r in cells if "gap_closed" in r]
            if with_oracle:
                row["gap_closed"], row["gap_closed_ci"] = pooled_gap(with_oracle)
                row["gap_cells"] = len(with_oracle)
            out.append(row)
    return out


def pooled_gap(cells: list[dict[str, Any]], seed: int = 0) -> tuple[float, tuple[float, float]]:
    """The share of the summed solo-to-oracle gap of ``cells`` that exchange closes, and its 95%
    percentile bootstrap interval (each cell's trials of each mode resampled)."""
    rng = np.random.default_rng(seed)
    closed = sum(c["solo"]["mean"] - c["exchange"]["mean"] for c in cells)
    gap = sum(c["solo"]["mean"] - c["oracle"]["mean"] for c in cells)
    boot_closed = np.zeros(BOOTSTRAP)
    boot_gap = np.zeros(BOOTSTRAP)
    for c in cells:
        s, e, o = (resampled_means(c[m]["times"], rng) for m in ("solo", "exchange", "oracle"))
        boot_closed += s - e
        boot_gap += s - o
    share = np.divide(boot_closed, boot_gap, out=np.zeros(BOOTSTRAP), where=boot_gap > 0)
    low, high = np.percentile(share, [2.5, 97.5])
    return closed / gap if gap > 0 else math.nan, (float(low), float(high))


def pooled_table(pools: list[dict[str, Any]]) -> str:
    """The pooled rows as Markdown."""
    head = ["family", "robots", "maps", "cells where exchange is faster", "paired trials",
            "exchange vs solo (geometric mean, 95% CI)", "p (Wilcoxon signed-rank, paired)",
            "gap to oracle closed, pooled (95% CI)"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in pools:
        cells = [r["family"], "all" if r["robots"] is None else str(r["robots"]), str(r["maps"]),
                 f"{r['faster']} of {r['cells']}", str(r["pairs"])]
        if "reduction" in r:
            low, high = r["reduction_ci"]
            cells += [f"{-100 * r['reduction']:+.1f}% ({-100 * high:+.1f} to {-100 * low:+.1f}%)",
                      f"{r['p']:.2g}"]
        else:
            cells += ["-", "-"]
        if "gap_closed" in r:
            cells.append(_gap_cell(r)
                         + (f", {r['gap_cells']} cells" if r["gap_cells"] < r["cells"] else ""))
        else:
            cells.append("-")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def resampled_means(times: list[float], rng: np.random.Generator) -> np.ndarray:
    """The means of BOOTSTRAP resamples (with replacement) of ``times``."""
    x = np.asarray(times, dtype=float)
    return x[rng.integers(len(x), size=(BOOTSTRAP, len(x)))].mean(axis=1)


def gap_interval(solo: list[float], exchange: list[float], oracle: list[float],
                 seed: int = 0) -> tuple[float, float]:
    """95% percentile bootstrap interval of the share of the solo-to-oracle gap that exchange
    closes: each mode's trials resampled with replacement; resamples where solo is no slower
    than oracle have no gap and count as closing none of it."""
    rng = np.random.default_rng(seed)
    s, e, o = (resampled_means(times, rng) for times in (solo, exchange, oracle))
    gap = s - o
    share = np.divide(s - e, gap, out=np.zeros(BOOTSTRAP), where=gap > 0)
    low, high = np.percentile(share, [2.5, 97.5])
    return float(low), float(high)


def _gap_cell(row: dict[str, Any]) -> str:
    low, high = row["gap_closed_ci"]
    return f"{100 * row['gap_closed']:.0f}% ({100 * low:.0f} to {100 * high:.0f}%)"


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
            cells.append(_gap_cell(r))
        else:
            cells.append("-")
        cells.append(", ".join(f"{m} {r[m]['trials']} ({r[m]['failed']}, {r[m]['unfinished']})"
                               for m in modes if m in r))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


FIG_DPI = 120
MIN_WIDTH_IN = 10.5         # 1260 px at FIG_DPI: readable whatever the number of panels
PANEL_IN = (4.2, 3.4)       # width and height of one map x robot-count panel
MAX_COLUMNS = 6             # panels side by side; more maps wrap onto further rows


def _panels(cells: list[tuple[str, int]], title: str, ylabel: str):
    """A figure with one panel per (map, robot count): robot counts in rows, maps in columns
    (wrapped onto more rows past MAX_COLUMNS), ``title`` over them all. Returns the figure and
    {cell: axes}."""
    import matplotlib.pyplot as plt

    maps = sorted({m for m, _ in cells}, key=map_key)
    counts = sorted({n for _, n in cells})
    columns = min(len(maps), MAX_COLUMNS)
    bands = math.ceil(len(maps) / columns)            # rows of panels per robot count
    width = max(MIN_WIDTH_IN, PANEL_IN[0] * columns)
    fig, axes = plt.subplots(len(counts) * bands, columns, squeeze=False, sharey=True,
                             figsize=(width, PANEL_IN[1] * len(counts) * bands + 1.3),
                             layout="constrained")
    fig.suptitle(title, fontsize=10)
    for ax in axes.flat:
        ax.set_visible(False)
    grid = {}
    for i, n in enumerate(counts):
        for j, name in enumerate(maps):
            ax = axes[i * bands + j // columns][j % columns]
            grid[(name, n)] = ax
            ax.set_title(f"{name}, {n} robots", fontsize=10)
            ax.set_visible((name, n) in cells)
    for row in axes:
        row[0].set_ylabel(ylabel)
    return fig, grid


def _save(fig, path: Path) -> None:
    import matplotlib.pyplot as plt

    fig.savefig(path, dpi=FIG_DPI)
    plt.close(fig)


def times_figure(rows: list[dict[str, Any]]):
    """Mean exploration time per mode in one panel per map and robot count, with 95% intervals
    and the number of trials on each bar (cf. Figure 3)."""
    require_extras()
    fig, grid = _panels([(r["map"], r["robots"]) for r in rows],
                        "Exploration time: sim seconds until every robot of a trial reached all "
                        "its goals; bar: mean over the trials,\nerror bar: 95% confidence "
                        "interval of that mean (Student t); n: trials", "exploration time (sim s)")
    for r in rows:
        ax = grid[(r["map"], r["robots"])]
        modes = [m for m in MODES if m in r and r[m]["times"]]
        means = [r[m]["mean"] for m in modes]
        bars = ax.bar(modes, means, yerr=[r[m]["ci"] for m in modes], capsize=3,
                      color=[MODE_COLOUR[m] for m in modes])
        ax.bar_label(bars, [f"n={len(r[m]['times'])}" for m in modes], label_type="center",
                     fontsize=8, color="white")
        ax.grid(axis="y", alpha=0.3)
    return fig


def plot_times(rows: list[dict[str, Any]], path: Path) -> None:
    _save(times_figure(rows), path)


def learning_figure(records: list[dict[str, Any]], step: float = 5.0):
    """Belief accuracy over sim time by mode, in one panel per map and robot count: the mean
    over trials of each trial's mean over its robots, with the 95% interval of that mean."""
    require_extras()
    ok = [r for r in records if r["status"] == "ok"]
    fig, grid = _panels(sorted({(r["map"], r["robots"]) for r in ok}),
                        "Belief accuracy: share of cells whose believed passability class is the "
                        "true one; line: mean over the trials of each trial's mean\nover its "
                        "robots (a robot that finished keeps its last value); band: 95% "
                        "confidence interval of that mean (Student t)", "belief accuracy")
    for (name, n), ax in grid.items():
        counts = []
        for mode in MODES:
            trials = [[c for c in r["accuracy"] if c] for r in ok
                      if (r["map"], r["robots"], r["mode"]) == (name, n, mode)]
            trials = [t for t in trials if t]
            if trials:
                _accuracy_curve(ax, mode, trials, step)
                counts.append(f"{mode} {len(trials)}")
        ax.set_title(f"{name}, {n} robots\ntrials: {', '.join(counts)}", fontsize=10)
        ax.set_xlabel("sim time (s)")
        ax.grid(alpha=0.3)
    handles = {h.get_label(): h for ax in grid.values() for h in ax.get_lines()}
    fig.legend([handles[m] for m in MODES if m in handles],
               [m for m in MODES if m in handles], loc="outside lower center",
               ncols=len(handles), frameon=False)
    return fig


def _accuracy_curve(ax, mode: str, trials: list[list[list[list[float]]]], step: float) -> None:
    """One mode's mean curve and band on ``ax`` from each trial's robots' accuracy curves."""
    end = max(c[-1][0] for curves in trials for c in curves)
    grid = np.arange(0.0, end + step, step)
    per_trial = np.array([np.mean([_hold(c, grid) for c in curves], axis=0) for curves in trials])
    mean = per_trial.mean(axis=0)
    ax.plot(grid, mean, color=MODE_COLOUR[mode], label=mode)
    if len(trials) > 1:
        stats = require_extras()
        half = (stats.t.ppf(0.975, len(trials) - 1) * per_trial.std(axis=0, ddof=1)
                / math.sqrt(len(trials)))
        ax.fill_between(grid, mean - half, mean + half, color=MODE_COLOUR[mode], alpha=0.2,
                        linewidth=0)


def plot_learning(records: list[dict[str, Any]], path: Path, step: float = 5.0) -> None:
    _save(learning_figure(records, step), path)


def _hold(curve: list[list[float]], grid: np.ndarray) -> np.ndarray:
    """A robot's accuracy at each grid time: its last value at or before it (held after it ends)."""
    times = np.array([p[0] for p in curve])
    values = np.array([p[1] for p in curve])
    index = np.clip(np.searchsorted(times, grid, side="right") - 1, 0, len(values) - 1)
    return values[index]


def family_figure(rows: list[dict[str, Any]], pools: list[dict[str, Any]]):
    """Per map of a family: how much faster exchange is than solo and how much of the gap to
    oracle it closes, beside the pooled figure and its interval; one row per robot count."""
    require_extras()
    import matplotlib.pyplot as plt

    per_count = [p for p in pools if p["robots"] is not None]
    fig, axes = plt.subplots(len(per_count), 2, squeeze=False, layout="constrained",
                             figsize=(max(MIN_WIDTH_IN, 0.45 * max(p["maps"] for p in pools) * 2),
                                      PANEL_IN[1] * len(per_count) + 1.3))
    fig.suptitle("Exchange against solo on each map of the family (bars) and pooled over its "
                 "maps (line: pooled figure, band: its 95% interval; time: geometric mean of\n"
                 "the paired trials' ratios, t interval; gap: summed over the maps, bootstrap "
                 "interval); p: Wilcoxon signed-rank test of the paired ratios", fontsize=10)
    for (ax_time, ax_gap), pool in zip(axes, per_count):
        cells = sorted((r for r in rows if family(r["map"]) == pool["family"]
                        and r["robots"] == pool["robots"] and "reduction" in r),
                       key=lambda r: map_key(r["map"]))
        names = [r["map"].partition(":")[2] or r["map"] for r in cells]
        where = f"{pool['family']}, {pool['robots']} robots"
        for ax, key, label in ((ax_time, "reduction", "exchange faster than solo (%)"),
                               (ax_gap, "gap_closed", "solo-to-oracle gap closed (%)")):
            values = [100 * r.get(key, math.nan) for r in cells]
            ax.bar(names, values, color=MODE_COLOUR["exchange"])
            if key in pool:
                low, high = pool[key + "_ci"]
                ax.axhline(100 * pool[key], color="black", linewidth=1)
                ax.axhspan(100 * low, 100 * high, color="black", alpha=0.12, linewidth=0)
            ax.axhline(0, color="grey", linewidth=0.5)
            ax.set_ylabel(label)
            ax.set_xlabel("map (random:N)" if pool["family"] == "random" else "map")
            ax.tick_params(axis="x", labelsize=8)
            ax.grid(axis="y", alpha=0.3)
        p = f", p = {pool['p']:.2g}" if "p" in pool else ""
        ax_time.set_title(f"{where}: {pool['faster']} of {pool['cells']} maps faster{p}",
                          fontsize=10)
        ax_gap.set_title(f"{where}: gap closed, pooled over {pool.get('gap_cells', 0)} maps",
                         fontsize=10)
    return fig


def write(records: list[dict[str, Any]], out: Path, header: str = "") -> str:
    """Write summary.md, times.png and learning.png into ``out`` (with the pooled table and
    family.png where the records hold a family of maps); returns the tables."""
    rows = comparisons(records)
    text = table(rows)
    pools = pooled(records, rows)
    if pools:
        text += "\n\nPooled over the family's maps:\n\n" + pooled_table(pools)
        _save(family_figure(rows, pools), out / "family.png")
    else:
        (out / "family.png").unlink(missing_ok=True)
    write_atomic(out / "summary.md", ((header + "\n\n" if header else "") + text + "\n").encode())
    plot_times(rows, out / "times.png")
    plot_learning(records, out / "learning.png")
    return text
