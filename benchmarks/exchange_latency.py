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
from collections.abc import Callable
from functools import partial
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


def per_code(codes: tuple[int, ...] = (0, *CODES)) -> dict[int, list]:
    """An empty list per message code (0: clock-sized messages)."""
    return {n: [] for n in codes}


# ------------------------------------------------------------------------------------ receiver


class RawTaker:
    """Takes the raw puts like the mesh takes its messages: zenoh's callback copies the payload out
    and hands it to a waiting thread; latency is stamped at both."""

    def __init__(self, done: list) -> None:
        self.done = done
        self.at_thread: dict[int, list[float]] = per_code()
        self.at_callback: dict[int, list[float]] = per_code()
        self._queue: deque = deque()
        self._ready = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()

    def on_sample(self, sample: zenoh.Sample) -> None:
        now = time.monotonic()
        n, sent = struct.unpack("<Id", sample.attachment.to_bytes())
        self.at_callback[n].append(now - sent)
        self._queue.append((n, sent, sample.payload.to_bytes()))
        self._ready.set()

    def _loop(self) -> None:
        while not self.done:
            if not self._ready.wait(0.2):
                continue
            self._ready.clear()
            now = time.monotonic()
            while self._queue:
                n, sent, _ = self._queue.popleft()
                self.at_thread[n].append(now - sent)

    def join(self) -> None:
        self._thread.join()


def time_stages() -> dict[int, list[list[float]]]:
    """Patch the inbox and the codec to stamp each bundle from tx: its arrival at zenoh's callback
    and the start of its decode (both from its send time), and the length of its decode."""
    stages: dict[int, list[list[float]]] = per_code(CODES)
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
            end = time.monotonic()
            stages[code_of(message.offers)].append(
                [arrived[0] - message.sim_time, start - message.sim_time, end - start]
            )
        return message

    Inbox.offer, codec.decode = timed_offer, timed_decode
    return stages


def take(mesh: Mesh, done: list) -> tuple[dict[int, list[float]], list[float]]:
    """Until ``done``: the latency of each clock tick and bundle taken from tx, and the arrival
    time of each offer from the flood."""
    ours: dict[int, list[float]] = per_code()
    flood_arrivals: list[float] = []
    last_clock = 0.0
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
                flood_arrivals.append(now)
        for sent, bundle in bundles.items():
            ours[code_of(bundle)].append(now - sent)
    return ours, flood_arrivals


def receiver(listen: str, connect: str, keys: str) -> None:
    """Child process: take bundles over the mesh and raw puts; print JSON figures at the end."""
    done: list = []
    raw = RawTaker(done)
    stages = time_stages()
    config = MeshConfig(swarm_id=SWARM, agent_id="rx", listen=[listen], connect=[connect],
                        rate_limit=1e6, rate_burst=1e6, queue_size=4096)  # fmt: skip
    with Mesh(config, Identity.load(f"{keys}/rx.key"), Roster.load(f"{keys}/{ROSTER}")) as mesh:
        subs = [
            mesh.session.declare_subscriber(f"{SWARM}/raw", raw.on_sample),
            mesh.session.declare_subscriber(f"{SWARM}/done", lambda s: done.append(1)),
        ]
        print(json.dumps({"ready": True}), flush=True)
        ours, flood_arrivals = take(mesh, done)
        counters = mesh.counters()
        raw.join()
        del subs
    result = {"ours": ours, "raw": raw.at_thread, "raw_cb": raw.at_callback,
              "flood": flood_arrivals, "counters": counters, "stages": stages}  # fmt: skip
    print(json.dumps(result), flush=True)


# -------------------------------------------------------------------------------------- sender


def print_codec(what: str, source: str, offers: list[dict]) -> None:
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


def codec_us(offers: list[dict]) -> float:
    """Median microseconds to encode ``offers`` as one bundle, plus those to decode it."""
    data = codec.encode_trees("tx", 0, 0.0, offers)
    return (timeit(lambda: codec.encode_trees("tx", 0, 0.0, offers), 100)
            + timeit(lambda: codec.decode(data), 100)) * 1e6  # fmt: skip


def publish_timed(mesh: Mesh, offers: list[dict], times: list[float]) -> None:
    """Publish ``offers`` stamped with the send time; add the time publish took to ``times``."""
    sent = time.monotonic()
    mesh.publish_trees(offers, sent)
    times.append(time.monotonic() - sent)


def interleave(count: int, ours: Callable[[], None], raw_pub: zenoh.Publisher, data: bytes,
               code: int) -> None:  # fmt: skip
    """``count`` times: ``ours()``, then a raw put of ``data`` stamped with ``code`` and its send
    time, 4 ms apart."""
    for _ in range(count):
        ours()
        time.sleep(0.004)
        raw_pub.put(data, attachment=struct.pack("<Id", code, time.monotonic()))
        time.sleep(0.004)


def send(mesh: Mesh, tx: Identity, bundles: dict[int, list[dict]], count: int
         ) -> tuple[dict[int, int], dict[int, list[float]], dict[int, list[float]]]:  # fmt: skip
    """``count`` clock ticks, then ``count`` bundles of each code, over the mesh, each beside a raw
    put of the same bytes. Returns each message's bytes and, per bundle code, the in-situ times of
    encode + put and of encode alone."""
    raw_pub = mesh.session.declare_publisher(  # the QoS of the mesh's tree publisher
        f"{SWARM}/raw", congestion_control=zenoh.CongestionControl.BLOCK, express=True
    )
    tiny = codec.encode_clock("tx", 0, 0.0, tx.sign)
    sizes = {0: len(tiny)}
    # the mesh's own path with a message too small to cost codec
    interleave(count, lambda: mesh.publish_clock(time.monotonic()), raw_pub, tiny, 0)
    publish: dict[int, list[float]] = per_code(CODES)  # encode + put, in situ
    encodes: dict[int, list[float]] = per_code(CODES)  # encode alone, in situ
    encode = codec.encode_trees

    def timed_encode(*args):
        start = time.monotonic()
        data = encode(*args)
        encodes[code_of(args[3])].append(time.monotonic() - start)
        return data

    codec.encode_trees = timed_encode
    try:
        for code, offers in bundles.items():
            data = codec.encode_trees("tx", 0, 0.0, offers, tx.sign)
            sizes[code] = len(data)
            interleave(count, partial(publish_timed, mesh, offers, publish[code]), raw_pub, data,
                       code)  # fmt: skip
    finally:
        codec.encode_trees = encode
    return sizes, publish, encodes


def exchange(bundles: dict[int, list[dict]], count: int, seconds: float) -> tuple:
    """Start the receiver, send it everything (``send``), then flood it for ``seconds``. Returns
    its figures, ``send``'s and the number of flood bundles sent."""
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
            sent = send(mesh, tx, bundles, count)
            flood_sent = flood(mesh.session, bundles[5], seconds,
                               Identity.load(f"{keys.name}/flood.key"))
            time.sleep(0.5)
            mesh.session.put(f"{SWARM}/done", b"")
            result = json.loads(child.stdout.readline())
    finally:
        child.wait(timeout=30)
        keys.cleanup()
    return result, sent, flood_sent


def print_latency(result: dict, count: int, sizes: dict[int, int], codec_times: dict[int, float]
                  ) -> None:  # fmt: skip
    print(f"one-way latency, {count} messages each, p50 / p99 in microseconds:")
    for n in (0, *CODES):
        ours = np.array(result["ours"][str(n)]) * 1e6
        raw = np.array(result["raw"][str(n)]) * 1e6
        raw_cb = np.median(result["raw_cb"][str(n)]) * 1e6
        p50o, p99o = np.percentile(ours, [50, 99])
        p50r, p99r = np.percentile(raw, [50, 99])
        if n == 0:
            what, extra = f"clock tick ({sizes[n]} B)", ""
        else:
            what = f"{label(n)} ({sizes[n]} B)"
            extra = (f"; ours minus encode+decode ({codec_times[n]:.0f} us): "
                     f"{(p50o - codec_times[n]) / p50r:.2f}x")  # fmt: skip
        print(f"  {what:34s} ours {p50o:6.0f} / {p99o:6.0f} (n={len(ours)}), "
              f"raw zenoh {p50r:5.0f} / {p99r:5.0f} (n={len(raw)}): "
              f"ours/raw at p50 {p50o / p50r:.2f}x{extra}; "
              f"raw at its callback {raw_cb:.0f}")  # fmt: skip


def print_stages(result: dict, publish: dict[int, list[float]], encodes: dict[int, list[float]]
                 ) -> None:  # fmt: skip
    print("where a bundle's time goes (in situ medians, us): encode | put | at the receiver's "
          "callback | decode starts | decode | taken  (from the send time)")  # fmt: skip
    for n in CODES:
        enc, pub = np.median(encodes[n]) * 1e6, np.median(publish[n]) * 1e6
        cb, start, dec = np.median(np.array(result["stages"][str(n)]), axis=0) * 1e6
        taken = np.median(result["ours"][str(n)]) * 1e6
        print(f"  {label(n)}: {enc:5.0f} | {pub - enc:4.0f} | {cb:5.0f} | {start:5.0f} | "
              f"{dec:5.0f} | {taken:5.0f}")  # fmt: skip


def print_intake(result: dict, flood_sent: int, seconds: float) -> None:
    arrivals = np.array(result["flood"])
    if arrivals.size > 5:
        bundles = arrivals.size / 5
        rate = bundles / (arrivals[-1] - arrivals[0])
        print(f"intake: {rate:.0f} bundles/s of 5 trees taken by one process "
              f"({bundles:.0f} taken of {flood_sent} sent in {seconds:.0f} s; the rest dropped "
              f"oldest-first); receiver counters {result['counters']}")  # fmt: skip


def run(count: int, seconds: float) -> None:
    rng = np.random.default_rng(3)
    trees, source = make_trees(20, rng)
    sampled_trees, _ = make_trees(20, rng, SAMPLE_FEATURES)
    plain, sampled = offers_of(trees), offers_of(sampled_trees, rng)
    bundles = {code: (sampled if code > SAMPLED else plain)[: code % SAMPLED] for code in CODES}
    print_codec("", source, plain)
    print_codec(f" + {SAMPLES} samples x {SAMPLE_FEATURES} features", source, sampled)
    codec_times = {code: codec_us(offers) for code, offers in bundles.items()}
    result, (sizes, publish, encodes), flood_sent = exchange(bundles, count, seconds)
    print_latency(result, count, sizes, codec_times)
    print_stages(result, publish, encodes)
    print_intake(result, flood_sent, seconds)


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
