"""Figures of swarm.exchange from one run: codec speed and size, one-way latency of a tree bundle
over our mesh beside a raw zenoh put of the same bytes, and how many bundles a process takes in.

    .venv/bin/python benchmarks/exchange_latency.py [--count 300] [--seconds 3]

Trees are ``swarm.agent.tree.Tree.fit`` on random data (50-200 nodes) when that module exists,
else valid random trees. Every figure is printed twice: for trees of 8 features sent without
samples, and for trees of 5 features (the agent's) each sent with 256 of its training samples
("+ samples"). Both processes run on this machine, so one-way latency is measured with
the system-wide monotonic clock: the sender stamps its send time (ours: the bundle's sim_time;
raw: an 8-byte attachment), the receiver subtracts it from its arrival time. "Ours" runs from
before ``publish_trees`` (encode included) to ``take_trees`` returning the decoded offers in the
receiver's own thread; "raw" from before ``session.put`` of the same bytes to a thread woken by
zenoh's callback, which copies the payload out (the same hand-off as the mesh's; the figure at the
callback itself is printed too), on a publisher with the QoS of the mesh's (blocking congestion
control, express). A table of in-situ stage times (encode, put, arrival at the receiver's
callback, start and length of decode) shows where a bundle's time goes. The clock-tick row
shows the mesh's own path (publisher, callback, signature check, inbox, wake-up of the receiving
loop, decode) with a message too small for the codec to matter. Every message of ours is signed
and verified (wire v4); the raw puts carry the same bytes unchecked. Targets: 20-tree decode
< 1 ms; ours <= 1.5x raw p50.
"""

from __future__ import annotations

import argparse
import json
import struct
import subprocess
import sys
import tempfile
import threading
import time
from collections import deque
from pathlib import Path

import numpy as np
import zenoh

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from swarm.exchange import codec  # noqa: E402
from swarm.exchange.config import MeshConfig, local_endpoints  # noqa: E402
from swarm.exchange.credentials import ROSTER, Identity, Roster, provision  # noqa: E402
from swarm.exchange.inbox import Inbox  # noqa: E402
from swarm.exchange.mesh import Mesh  # noqa: E402
from swarm.exchange.testing import random_samples, random_tree  # noqa: E402

SWARM = "bench"
SIZES = (1, 5, 20)
SAMPLES, SAMPLE_FEATURES = 256, 5  # per tree of a "+ samples" bundle
SAMPLED = 100  # a bundle's code: its tree count, plus SAMPLED when its trees carry samples
CODES = (*SIZES, *(SAMPLED + n for n in SIZES))
FLOOD_SEQ0 = 1 << 33  # seqs >= 2**32 are packed as uint64: patchable in place


def make_trees(n: int, rng: np.random.Generator, n_features: int = 8) -> tuple[list[dict], str]:
    try:
        from swarm.agent.tree import Tree
    except ImportError:
        trees = [random_tree(rng, int(rng.integers(25, 100)) * 2 + 1, n_features) for _ in range(n)]
        return trees, "random"
    trees = []
    while len(trees) < n:
        X = rng.normal(size=(600, n_features))
        y = (X[:, 0] + 0.5 * X[:, 1] * X[:, 2] + rng.normal(scale=0.7, size=600) > 0).astype(int)
        y += (X[:, 3] > 1.0).astype(int)
        tree = Tree.fit(X, y, max_nodes=int(rng.integers(50, 201)),
                        features=[f"f{j}" for j in range(n_features)])  # fmt: skip
        d = tree.to_dict()
        if 50 <= len(d["feature"]) <= 201:
            trees.append(d)
    return trees, "Tree.fit"


def offers_of(trees: list[dict], rng: np.random.Generator | None = None) -> list[dict]:
    """Offers of ``trees``, each with SAMPLES random samples when ``rng`` is given."""
    return [{"tree": t, "fitness": 0.7, "origin": "tx", "age": 3,
             "samples": None if rng is None else random_samples(rng, t, SAMPLES)}
            for t in trees]  # fmt: skip


def code_of(offers: list[dict]) -> int:
    return len(offers) + SAMPLED * (offers[0]["samples"] is not None)


def label(code: int) -> str:
    return f"{code % SAMPLED:2d} trees{' + samples' if code > SAMPLED else ''}"


def timeit(fn, repeat: int) -> float:
    """Median seconds of ``fn()``."""
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return float(np.median(times))


def codec_figures(offers: list[dict]) -> dict:
    one, twenty = offers[:1], offers[:20]
    data1 = codec.encode_trees("tx", 1, 0.0, one)
    data20 = codec.encode_trees("tx", 1, 0.0, twenty)
    nodes = sum(len(o["tree"]["feature"]) for o in twenty)
    key = Identity.generate("tx")
    roster = Roster({"tx": key.public_key})
    clock = codec.encode_clock("tx", 1, 0.0)
    per = {
        "sign_us_clock": timeit(lambda: key.sign(clock), 500) * 1e6,
        "verify_us_clock": timeit(lambda: roster.verify("tx", key.sign(clock), clock), 500) * 1e6,
        "sign_us_bundle_1": timeit(lambda: key.sign(data1), 500) * 1e6,
        "sign_us_bundle_20": timeit(lambda: key.sign(data20), 200) * 1e6,
        "encode_us_per_tree_1": timeit(lambda: codec.encode_trees("tx", 1, 0.0, one), 500) * 1e6,
        "decode_us_per_tree_1": timeit(lambda: codec.decode(data1), 500) * 1e6,
        "encode_ms_bundle_20": timeit(lambda: codec.encode_trees("tx", 1, 0.0, twenty), 200) * 1e3,
        "decode_ms_bundle_20": timeit(lambda: codec.decode(data20), 200) * 1e3,
    }
    signature = key.sign(data20)
    per["verify_us_bundle_20"] = timeit(lambda: roster.verify("tx", signature, data20), 200) * 1e6
    per["verify_us_clock"] -= per["sign_us_clock"]
    per["encode_us_per_tree_20"] = per["encode_ms_bundle_20"] * 1e3 / 20
    per["decode_us_per_tree_20"] = per["decode_ms_bundle_20"] * 1e3 / 20
    per["bytes_20"] = len(data20)
    per["nodes_20"] = nodes
    per["bytes_per_node"] = len(data20) / nodes
    return per


# ------------------------------------------------------------------------------------ receiver


def receiver(listen: str, connect: str, keys: str) -> None:
    """Child process: take bundles over the mesh and raw puts; print JSON figures at the end."""
    raw: dict[int, list[float]] = {n: [] for n in (0, *CODES)}  # 0: clock-sized messages
    raw_cb: dict[int, list[float]] = {n: [] for n in (0, *CODES)}  # at zenoh's callback
    done = []
    raw_queue: deque = deque()
    raw_ready = threading.Event()

    def on_raw(sample: zenoh.Sample) -> None:
        # like the mesh: the callback copies the payload out and hands it to a waiting thread
        now = time.monotonic()
        n, sent = struct.unpack("<Id", sample.attachment.to_bytes())
        raw_cb[n].append(now - sent)
        raw_queue.append((n, sent, sample.payload.to_bytes()))
        raw_ready.set()

    def raw_loop() -> None:
        while not done:
            if not raw_ready.wait(0.2):
                continue
            raw_ready.clear()
            now = time.monotonic()
            while raw_queue:
                n, sent, _ = raw_queue.popleft()
                raw[n].append(now - sent)

    raw_thread = threading.Thread(target=raw_loop, daemon=True)
    raw_thread.start()

    stages: dict[int, list[list[float]]] = {n: [] for n in CODES}  # per bundle, see below
    arrived = [0.0]  # when zenoh's callback last handed a tree bundle to the inbox
    inbox_offer, real_decode = Inbox.offer, codec.decode

    def timed_offer(self, channel, *args, **kwargs):  # zenoh's thread, before the inbox copy
        if channel == "trees":
            arrived[0] = time.monotonic()
        return inbox_offer(self, channel, *args, **kwargs)

    def timed_decode(data):
        start = time.monotonic()
        message = real_decode(data)
        if message.kind == "trees" and message.sender == "tx":
            end = time.monotonic()  # arrival, start of decode, end of decode (from send)
            stages[code_of(message.offers)].append(
                [arrived[0] - message.sim_time, start - message.sim_time, end - start]
            )
        return message

    Inbox.offer, codec.decode = timed_offer, timed_decode
    config = MeshConfig(swarm_id=SWARM, agent_id="rx", listen=[listen], connect=[connect],
                        rate_limit=1e6, rate_burst=1e6, queue_size=4096)  # fmt: skip
    ours: dict[int, list[float]] = {n: [] for n in (0, *CODES)}
    flood: list[float] = []
    last_clock = 0.0
    with Mesh(config, Identity.load(f"{keys}/rx.key"), Roster.load(f"{keys}/{ROSTER}")) as mesh:
        subs = [
            mesh.session.declare_subscriber(f"{SWARM}/raw", on_raw),
            mesh.session.declare_subscriber(f"{SWARM}/done", lambda s: done.append(1)),
        ]
        print(json.dumps({"ready": True}), flush=True)
        while not done:
            mesh.wait(0.2)
            offers = mesh.take_trees()
            now = time.monotonic()
            clock = mesh.peer_clocks().get("tx", last_clock)
            if clock != last_clock:
                ours[0].append(time.monotonic() - clock)
                last_clock = clock
            bundles: dict[float, list[dict]] = {}
            for offer in offers:
                if offer["sender"] == "tx":
                    bundles.setdefault(offer["sim_time"], []).append(offer)
                else:
                    flood.append(now)
            for sent, bundle in bundles.items():
                ours[code_of(bundle)].append(now - sent)
        counters = mesh.counters()
        raw_thread.join()
        del subs
    result = {"ours": ours, "raw": raw, "raw_cb": raw_cb, "flood": flood, "counters": counters,
              "stages": stages}  # fmt: skip
    print(json.dumps(result), flush=True)


# -------------------------------------------------------------------------------------- sender


def run(count: int, seconds: float) -> None:
    rng = np.random.default_rng(3)
    trees, source = make_trees(20, rng)
    sampled_trees, _ = make_trees(20, rng, SAMPLE_FEATURES)
    plain, sampled = offers_of(trees), offers_of(sampled_trees, rng)

    def bundle(code: int) -> list[dict]:
        return (sampled if code > SAMPLED else plain)[: code % SAMPLED]

    for what, offers in (("", plain), (f" + {SAMPLES} samples x {SAMPLE_FEATURES} features",
                                       sampled)):  # fmt: skip
        sizes = [len(o["tree"]["feature"]) for o in offers]
        print(f"trees{what}: {source}, nodes per tree {min(sizes)}..{max(sizes)}")
        figures = codec_figures(offers)
        print(f"  encode: {figures['encode_us_per_tree_1']:.0f} us/tree (1-tree bundle), "
              f"{figures['encode_us_per_tree_20']:.0f} us/tree (20-tree bundle)")  # fmt: skip
        print(f"  decode: {figures['decode_us_per_tree_1']:.0f} us/tree (1-tree bundle), "
              f"{figures['decode_us_per_tree_20']:.0f} us/tree (20-tree bundle)")  # fmt: skip
        print(f"  20-tree bundle: {figures['bytes_20']} bytes, {figures['nodes_20']} nodes, "
              f"{figures['bytes_per_node']:.1f} bytes/node, decode "
              f"{figures['decode_ms_bundle_20']:.3f} ms (target < 1 ms), "
              f"encode {figures['encode_ms_bundle_20']:.3f} ms")  # fmt: skip
        print(f"  Ed25519: sign {figures['sign_us_bundle_1']:.0f} us (1-tree bundle), "
              f"{figures['sign_us_bundle_20']:.0f} us (20-tree), verify "
              f"{figures['verify_us_bundle_20']:.0f} us (20-tree); a clock tick: sign "
              f"{figures['sign_us_clock']:.0f} us, verify {figures['verify_us_clock']:.0f} us")

    codec_times = {}
    for code in CODES:
        offers = bundle(code)
        data = codec.encode_trees("tx", 0, 0.0, offers)
        codec_times[code] = (timeit(lambda o=offers: codec.encode_trees("tx", 0, 0.0, o), 100)
                             + timeit(lambda d=data: codec.decode(d), 100)) * 1e6  # fmt: skip
    plan = local_endpoints(2)
    keys = tempfile.TemporaryDirectory()
    provision(keys.name, ["tx", "rx", "flood"])
    child = subprocess.Popen(
        [sys.executable, __file__, "--receiver", plan[1].listen, plan[0].listen, keys.name],
        stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    tx = Identity.load(f"{keys.name}/tx.key")
    try:
        assert json.loads(child.stdout.readline())["ready"]
        config = MeshConfig(swarm_id=SWARM, agent_id="tx", listen=[plan[0].listen],
                            connect=[plan[1].listen])  # fmt: skip
        with Mesh(config, tx, Roster.load(f"{keys.name}/{ROSTER}")) as mesh:
            deadline = time.monotonic() + 20
            while "rx" not in mesh.peers() and time.monotonic() < deadline:
                time.sleep(0.01)
            session = mesh.session
            raw_pub = session.declare_publisher(  # the QoS of the mesh's tree publisher
                f"{SWARM}/raw", congestion_control=zenoh.CongestionControl.BLOCK, express=True
            )
            tiny = codec.encode_clock("tx", 0, 0.0, tx.sign)
            publish: dict[int, list[float]] = {n: [] for n in CODES}  # encode + put, in situ
            encodes: dict[int, list[float]] = {n: [] for n in CODES}  # encode alone, in situ
            encode = codec.encode_trees

            def timed_encode(*args):
                start = time.monotonic()
                data = encode(*args)
                encodes[code_of(args[3])].append(time.monotonic() - start)
                return data

            codec.encode_trees = timed_encode
            for _ in range(count):  # the mesh's own path with a message too small to cost codec
                mesh.publish_clock(time.monotonic())
                time.sleep(0.004)
                raw_pub.put(tiny, attachment=struct.pack("<Id", 0, time.monotonic()))
                time.sleep(0.004)
            for code in CODES:
                offers = bundle(code)
                data = codec.encode_trees("tx", 0, 0.0, offers, tx.sign)
                for _ in range(count):
                    sent = time.monotonic()
                    mesh.publish_trees(offers, sent)
                    publish[code].append(time.monotonic() - sent)
                    time.sleep(0.004)
                    raw_pub.put(data, attachment=struct.pack("<Id", code, time.monotonic()))
                    time.sleep(0.004)
            codec.encode_trees = encode
            flood_sent = flood(session, plain[:5], seconds,
                               Identity.load(f"{keys.name}/flood.key"))
            time.sleep(0.5)
            session.put(f"{SWARM}/done", b"")
            result = json.loads(child.stdout.readline())
    finally:
        child.wait(timeout=30)
        keys.cleanup()

    print(f"one-way latency, {count} messages each, p50 / p99 in microseconds:")
    for n in (0, *CODES):
        ours = np.array(result["ours"][str(n)]) * 1e6
        raw = np.array(result["raw"][str(n)]) * 1e6
        raw_cb = np.median(result["raw_cb"][str(n)]) * 1e6
        p50o, p99o = np.percentile(ours, [50, 99])
        p50r, p99r = np.percentile(raw, [50, 99])
        if n == 0:
            what = f"clock tick ({len(tiny)} B)"
            extra = ""
        else:
            data = codec.encode_trees("tx", 0, 0.0, bundle(n), tx.sign)
            what = f"{label(n)} ({len(data)} B)"
            codec_us = codec_times[n]
            extra = (f"; ours minus encode+decode ({codec_us:.0f} us): "
                     f"{(p50o - codec_us) / p50r:.2f}x")  # fmt: skip
        print(f"  {what:34s} ours {p50o:6.0f} / {p99o:6.0f} (n={len(ours)}), "
              f"raw zenoh {p50r:5.0f} / {p99r:5.0f} (n={len(raw)}): "
              f"ours/raw at p50 {p50o / p50r:.2f}x{extra}; "
              f"raw at its callback {raw_cb:.0f}")  # fmt: skip
    print("where a bundle's time goes (in situ medians, us): encode | put | at the receiver's "
          "callback | decode starts | decode | taken  (from the send time)")  # fmt: skip
    for n in CODES:
        enc, pub = np.median(encodes[n]) * 1e6, np.median(publish[n]) * 1e6
        cb, start, dec = np.median(np.array(result["stages"][str(n)]), axis=0) * 1e6
        taken = np.median(result["ours"][str(n)]) * 1e6
        print(f"  {label(n)}: {enc:5.0f} | {pub - enc:4.0f} | {cb:5.0f} | {start:5.0f} | "
              f"{dec:5.0f} | {taken:5.0f}")  # fmt: skip
    arrivals = np.array(result["flood"])
    if arrivals.size > 5:
        bundles = arrivals.size / 5
        rate = bundles / (arrivals[-1] - arrivals[0])
        print(f"intake: {rate:.0f} bundles/s of 5 trees taken by one process "
              f"({bundles:.0f} taken of {flood_sent} sent in {seconds:.0f} s; the rest dropped "
              f"oldest-first); receiver counters {result['counters']}")  # fmt: skip


def flood(session: zenoh.Session, offers: list[dict], seconds: float, key: Identity) -> int:
    """Put pre-encoded 5-tree bundles of a member (fresh seq and signature each) on the mesh's
    tree key as fast as we can."""
    offers = [{**offer, "origin": "flood"} for offer in offers]
    data = bytearray(codec.encode_trees("flood", FLOOD_SEQ0, 0.0, offers, key.sign))
    at = data.index(b"\xa3seq\xcf") + 5
    context = f"swarm/{SWARM}/".encode()
    publisher = session.declare_publisher(
        f"swarm/{SWARM}/trees/flood", congestion_control=zenoh.CongestionControl.BLOCK
    )
    sent = 0
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        data[at : at + 8] = struct.pack(">Q", FLOOD_SEQ0 + sent)
        data[-codec.SIG_BYTES :] = key.sign(context + bytes(data[: -codec.SIG_BYTES]))
        publisher.put(bytes(data))
        sent += 1
    return sent


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--count", type=int, default=300, help="bundles per size for latency")
    parser.add_argument("--seconds", type=float, default=3.0, help="length of the intake flood")
    parser.add_argument(
        "--receiver", nargs=3, metavar=("LISTEN", "CONNECT", "KEYS"), help=argparse.SUPPRESS
    )
    args = parser.parse_args()
    if args.receiver:
        receiver(*args.receiver)
    else:
        run(args.count, args.seconds)


if __name__ == "__main__":
    main()
