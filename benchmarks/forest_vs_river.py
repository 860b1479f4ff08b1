"""Prequential benchmark: EvolutionaryForest beside River's ARF(10) and Hoeffding tree.

Run by hand (river >= 0.27 is in the `bench` extra):

    .venv/bin/python benchmarks/forest_vs_river.py [--sea 20000] [--terrain 20000] [--long 200000]

It first prints River's version and what loading the forest's compiled kernels cost this
process (the first run on a machine compiles them). For every stream (Bananas and Phishing
whole, SEA drift and the terrain stream at 20,000 samples) it prints test-then-train accuracy,
samples per second of this process's CPU time (predict + learn; on a shared machine the wall
time of one learner's run depends on what else runs meanwhile), the throughput as a multiple of
ARF(10)'s on the same stream in the same run (the learners take the stream in turns, 1,024
samples each, so that they meet the same load), the model's size (pickled bytes) after the
stream, and whether the forest's targets hold (learn_one at least ARF(10)'s speed,
learn_many(32) at least 3x, accuracy at or above ARF(10)'s); then early accuracy (prequential
over the first 100 and 300 samples of the terrain stream, mean of 5 terrain seeds: the robot
agent learns from only a few hundred samples, a few per control tick); then the forest's traced
memory at every 50k samples of a long SEA stream. Figures depend on the machine and its load:
compare the columns of one run, not runs.

The forest runs with its defaults but two (:data:`STREAM_PARAMS`), as a user would choose them
for a general stream of thousands of samples: every tree votes, and a split may leave one
sample on a side. The defaults (the fittest half votes, two samples a side) suit the robot
agent, which learns from a few hundred samples and meets adopted trees; there the weakest half
are newborn or foreign trees. On the four streams here, all 20 voting was more accurate
than the half on each stream, in both learn_one and learn_many (measured with n_voters 5, 10
and 20). With one sample a side, the mean over forest seeds 0-2 was higher on the terrain stream
(0.9387 / 0.9386 against 0.9365 / 0.9358), Bananas' learn_many and SEA drift's learn_one, and
lower by at most 0.23 points on the other four figures; on five streams not tuned on (Agrawal,
Hyperplane, RandomRBF drift, LED, the islands terrain; 10,000 samples each) it was higher on 7
of the 10 figures and lower by at most 0.49 points on the other 3.

learn_many(32) is tested on each batch before it learns any of it, so that on a short stream
(Phishing has 1,250 samples) it starts 32 samples late. ARF(10) is run a second time tested the
same way (``ARF(10), 32 delayed``), so that its accuracy under the same delay is beside it.
"""

from __future__ import annotations

import argparse
import itertools
import pickle
import time
import tracemalloc

import numpy as np
import river
from river import datasets, forest, tree
from river.datasets import synth

from swarm.agent import kernels
from swarm.agent.forest import EvolutionaryForest


def sea_drift(n: int, seed: int = 7):
    stream = synth.ConceptDriftStream(
        stream=synth.SEA(variant=0, noise=0.1, seed=seed),
        drift_stream=synth.ConceptDriftStream(
            stream=synth.SEA(variant=2, noise=0.1, seed=seed + 1),
            drift_stream=synth.SEA(variant=1, noise=0.1, seed=seed + 2),
            position=n // 3,
            width=n // 50,
            seed=seed,
        ),
        position=n // 3,
        width=n // 50,
        seed=seed,
    )
    return list(itertools.islice(stream, n))


def terrain(n: int, seed: int = 3):
    try:
        from swarm.world.maps import load_map
    except ImportError:
        return None
    m = load_map("bands")
    rng = np.random.default_rng(seed)
    r = rng.integers(0, m.appearance.shape[0], n)
    c = rng.integers(0, m.appearance.shape[1], n)
    feats = m.appearance[r, c].astype(float)
    feats += rng.normal(0, 0.1 * feats.std(axis=0) + 1e-9, feats.shape)
    names = list(getattr(m, "feature_names", [str(j) for j in range(feats.shape[1])]))
    return [
        (dict(zip(names, row.tolist(), strict=True)), float(k))
        for row, k in zip(feats, m.kp[r, c], strict=True)
    ]


STREAM_PARAMS = {"n_voters": 20, "min_samples_leaf": 1}  # see the docstring


def ef():
    """The forest as this benchmark runs it."""
    return EvolutionaryForest(seed=0, **STREAM_PARAMS)


DELAYED = "ARF(10), 32 delayed"  # tested as learn_many(32) is: a batch before learning it
CHUNK = 1024  # samples each learner takes in turn (all learners see the machine's same load)


def arrays(data):
    """A stream as (X, y) arrays, columns in the first sample's key order."""
    keys = list(data[0][0])
    X = np.array([[x.get(k, 0.0) for k in keys] for x, _ in data], dtype=float)
    return X, np.array([v for _, v in data])


def run_one(model, data, X, y, hits=None):
    """Test then train on each (x, y) of ``data``: (correct predictions, CPU seconds)."""
    ok = 0
    t0 = time.process_time()
    for x, label in data:
        hit = model.predict_one(x) == label
        ok += hit
        if hits is not None:
            hits.append(bool(hit))
        model.learn_one(x, label)
    return ok, time.process_time() - t0


def run_batch(model, data, X, y, hits=None, batch=32):
    """Test then train on batches of ``batch`` rows of (X, y): (correct, CPU seconds)."""
    ok = 0
    t0 = time.process_time()
    for s in range(0, len(X), batch):
        pred = model.predict_many(X[s : s + batch])
        hit = pred == y[s : s + batch] if pred[0] is not None else np.zeros(len(pred), bool)
        ok += int(hit.sum())
        if hits is not None:
            hits.extend(hit.tolist())
        model.learn_many(X[s : s + batch], y[s : s + batch])
    return ok, time.process_time() - t0


def run_delayed(model, data, X, y, hits=None, batch=32):
    """Test then train a one-at-a-time learner as :func:`run_batch` tests a batch learner:
    each batch of ``batch`` samples is predicted before any of it is learned."""
    ok = 0
    t0 = time.process_time()
    for s in range(0, len(data), batch):
        part = data[s : s + batch]
        hit = [model.predict_one(x) == label for x, label in part]
        ok += sum(hit)
        if hits is not None:
            hits.extend(hit)
        for x, label in part:
            model.learn_one(x, label)
    return ok, time.process_time() - t0


def early_accuracy(n_seeds: int = 5, marks=(100, 300)) -> None:
    """Prequential accuracy over the first samples of the terrain stream, mean over seeds."""
    learners = {
        "EF learn_one": (ef, run_one),
        "EF learn_many(4)": (
            ef,
            lambda m, d, X, y, hits: run_batch(m, d, X, y, hits, batch=4),
        ),
        "EF learn_many(32)": (ef, run_batch),
        "ARF(10)": (lambda: forest.ARFClassifier(n_models=10, seed=0), run_one),
    }
    if terrain(10) is None:
        return
    print()
    print(f"Early accuracy on the terrain stream (first samples, mean of {n_seeds} seeds)")
    print("| learner | " + " | ".join(f"first {k}" for k in marks) + " |")
    print("|---|" + "---:|" * len(marks))
    for lname, (make, run) in learners.items():
        accs = np.zeros(len(marks))
        for seed in range(n_seeds):
            hits: list[bool] = []
            data = terrain(max(marks), seed=100 + seed)
            run(make(), data, *arrays(data), hits=hits)
            accs += [np.mean(hits[:k]) for k in marks]
        print(f"| {lname} | " + " | ".join(f"{a / n_seeds:.3f}" for a in accs) + " |", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sea", type=int, default=20_000)
    ap.add_argument("--terrain", type=int, default=20_000)
    ap.add_argument("--long", type=int, default=200_000)
    ap.add_argument("--streams", action=argparse.BooleanOptionalAction, default=True)
    args = ap.parse_args()
    loaded = kernels.warm()
    print(f"River {river.__version__}; the forest's kernels compiled or loaded in {loaded:.1f} s "
          f"(numba keeps them: later processes only load them)", flush=True)
    if args.streams:
        compare(args)
    if args.long:
        long_memory(args.long)


def compare(args) -> None:

    streams = {
        "Bananas": list(datasets.Bananas()),
        "Phishing": [(x, int(y)) for x, y in datasets.Phishing()],
        f"SEA drift {args.sea // 1000}k": sea_drift(args.sea),
    }
    t = terrain(args.terrain)
    if t is None:
        print("swarm.world is not available: no terrain stream")
    else:
        streams[f"terrain bands {args.terrain // 1000}k"] = t

    learners = {
        "EF learn_one": (ef, run_one),
        "EF learn_many(32)": (ef, run_batch),
        "ARF(10)": (lambda: forest.ARFClassifier(n_models=10, seed=0), run_one),
        DELAYED: (lambda: forest.ARFClassifier(n_models=10, seed=0), run_delayed),
        "HoeffdingTree": (lambda: tree.HoeffdingTreeClassifier(), run_one),
    }
    rows = []
    for sname, data in streams.items():
        X, y = arrays(data)
        models = {lname: make() for lname, (make, _) in learners.items()}
        ok = dict.fromkeys(learners, 0)
        cpu = dict.fromkeys(learners, 0.0)
        for s in range(0, len(data), CHUNK):  # the learners take the stream in turns
            for lname, (_, run) in learners.items():
                hits, seconds = run(models[lname], data[s : s + CHUNK], X[s : s + CHUNK],
                                    y[s : s + CHUNK])
                ok[lname] += hits
                cpu[lname] += seconds
        for lname, model in models.items():
            acc, sps = ok[lname] / len(data), len(data) / cpu[lname]
            size = len(pickle.dumps(model)) / 1024
            rows.append((sname, lname, acc, sps, size))
            print(
                f"  {sname:18s} {lname:18s} acc {acc:.4f}  {sps:8.0f}/s  {size:8.0f} KB", flush=True
            )

    print()
    print("| stream | learner | prequential accuracy | samples/CPU s | x ARF(10) "
          "| model size (KB) |")
    print("|---|---|---:|---:|---:|---:|")
    arf = {sname: sps for sname, lname, _, sps, _ in rows if lname == "ARF(10)"}
    for sname, lname, acc, sps, size in rows:
        ratio = sps / arf[sname]
        print(f"| {sname} | {lname} | {acc:.4f} | {sps:,.0f} | {ratio:.2f} | {size:,.0f} |")
    targets(rows)
    early_accuracy()


def targets(rows) -> None:
    """Per stream: EF learn_one at least as fast as ARF(10), learn_many(32) at least 3x, each at
    or above ARF(10)'s accuracy: learn_one's against ARF(10) tested sample by sample,
    learn_many(32)'s against it both sample by sample and with the same 32-sample delay."""
    got = {(sname, lname): (acc, sps) for sname, lname, acc, sps, _ in rows}
    print()
    print(f"Targets against ARF(10) of River {river.__version__}, same run")
    print("| stream | learn_one speed >= 1x | learn_many(32) speed >= 3x | learn_one accuracy "
          ">= ARF(10) | learn_many(32) accuracy >= ARF(10): sample by sample, 32 delayed |")
    print("|---|---|---|---|---|")
    yes = {True: "yes", False: "NO"}
    for sname in dict.fromkeys(s for s, _ in got):
        acc_arf, sps_arf = got[(sname, "ARF(10)")]
        acc_late = got[(sname, DELAYED)][0]
        (acc_one, sps_one), (acc_many, sps_many) = (got[(sname, f"EF {m}")]
                                                    for m in ("learn_one", "learn_many(32)"))
        one = sps_one / sps_arf
        many = sps_many / sps_arf
        print(f"| {sname} | {one:.2f}x {yes[one >= 1]} | {many:.2f}x {yes[many >= 3]} | "
              f"{acc_one:.4f} vs {acc_arf:.4f} {yes[acc_one >= acc_arf]} | {acc_many:.4f} vs "
              f"{acc_arf:.4f} {yes[acc_many >= acc_arf]}, vs {acc_late:.4f} "
              f"{yes[acc_many >= acc_late]} |")


def long_memory(n: int) -> None:
    """Traced memory of the forest along a long SEA stream (flat once reservoirs are full)."""
    if n:
        data = sea_drift(n, seed=11)
        X = np.array([[x[k] for k in sorted(x)] for x, _ in data], dtype=float)
        y = np.array([v for _, v in data])
        model = ef()
        tracemalloc.start()
        marks = {}
        t0 = time.perf_counter()
        for s in range(0, len(X), 256):
            model.learn_many(X[s : s + 256], y[s : s + 256])
            done = min(s + 256, len(X))
            if done // 50_000 > s // 50_000 or done >= len(X):  # crossed a multiple of 50k
                marks[done] = tracemalloc.get_traced_memory()
        elapsed = time.perf_counter() - t0
        tracemalloc.stop()
        print()
        print(
            f"EvolutionaryForest on a {n:,}-sample SEA stream, learn_many(256), "
            f"{n / elapsed:,.0f} samples/s under tracemalloc"
        )
        print("| samples | traced memory now (KB) | traced peak so far (KB) |")
        print("|---:|---:|---:|")
        for k, (cur, peak) in marks.items():
            print(f"| {k:,} | {cur / 1024:,.0f} | {peak / 1024:,.0f} |")


if __name__ == "__main__":
    main()
