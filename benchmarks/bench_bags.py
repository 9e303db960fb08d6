"""Bag read + decode throughput, as a ratio to plain ``cat``-speed reading of the same files.

For each format (ROS 1, ROS 2 sqlite3, ROS 2 mcap) a synthetic drive is written once, then read
warm (page cache) four ways, each timed as the best of ``--repeat`` runs:

* ``cat``: the bag's files read in 1 MiB blocks (the baseline: 1.00),
* ``raw``: rosbags ``AnyReader.messages()`` without deserializing,
* ``deser``: every message deserialized,
* ``open``: opening the bag alone (rosbags parses the embedded type definitions; the
  deserializers are generated on first use) — a fixed cost included in the next three,
* ``warm``: a second deserializing pass in the same open reader (steady state),
* ``frames``: :func:`prlp.bags.stream.iter_frames` — clouds decoded to (N, 4) float32 and NaN
  filtered, images decoded, detections, ego interpolated: what perception receives.

Throughput is file megabytes per second; ratio = throughput / cat throughput.

Run: ``.venv/bin/python benchmarks/bench_bags.py [--duration 8] [--repeat 3] [--image jpeg|raw]``
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from prlp.bags.reader import bag_files, open_bag
from prlp.bags.stream import iter_frames
from prlp.bags.write import FORMATS, bag_target
from prlp.sim.drive import DriveOptions, write_drive


def _size(bag: Path) -> int:
    return sum(f.stat().st_size for f in bag_files(bag))


def _cat(bag: Path) -> int:
    n = 0
    for file in bag_files(bag):
        with file.open("rb") as fh:
            while block := fh.read(1 << 20):
                n += len(block)
    return n


def _raw(bag: Path) -> int:
    with open_bag(bag) as reader:
        return sum(len(raw) for _, _, raw in reader.messages())


def _deser(bag: Path) -> int:
    with open_bag(bag) as reader:
        n = 0
        for conn, _, raw in reader.messages():
            reader.deserialize(raw, conn.msgtype)
            n += 1
        return n


def _deser_warm(bag: Path, repeat: int) -> float:
    """Best time of a second deserializing pass in one open reader (deserializers compiled)."""
    with open_bag(bag) as reader:
        best = float("inf")
        for _ in range(repeat + 1):
            t0 = time.perf_counter()
            for conn, _, raw in reader.messages():
                reader.deserialize(raw, conn.msgtype)
            best = min(best, time.perf_counter() - t0)
        return best


def _open(bag: Path) -> int:
    with open_bag(bag) as reader:
        return len(reader.connections)


def _frames(bag: Path) -> int:
    return sum(1 for _ in iter_frames(bag))


def _best(fn, bag: Path, repeat: int) -> tuple[float, int]:
    best, out = float("inf"), 0
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn(bag)
        best = min(best, time.perf_counter() - t0)
    return best, out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=8.0, help="drive length (s)")
    ap.add_argument("--repeat", type=int, default=3, help="timed runs per case (best is kept)")
    ap.add_argument("--image", choices=["jpeg", "raw"], default="jpeg")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="prlp-bench-bags-") as tmp:
        rows = []
        for fmt in FORMATS:
            bag = write_drive(
                bag_target(tmp, "bench", fmt),
                "crossing",
                fmt,
                seed=0,
                duration_s=args.duration,
                options=DriveOptions(image=args.image),
            )
            size_mb = _size(bag) / 1e6
            _cat(bag)  # warm the page cache
            t_cat, _ = _best(_cat, bag, max(args.repeat, 5))
            t_open, _ = _best(_open, bag, args.repeat)
            t_raw, _ = _best(_raw, bag, args.repeat)
            t_des, n_msgs = _best(_deser, bag, args.repeat)
            t_warm = _deser_warm(bag, args.repeat)
            t_frm, n_frames = _best(_frames, bag, args.repeat)
            rows.append(
                (fmt, size_mb, n_msgs, n_frames, t_cat, t_open, t_raw, t_des, t_warm, t_frm)
            )
    print(
        f"\nbag read + decode throughput ({args.duration:g} s synthetic drive, "
        f"{args.image} images; warm cache; best of {args.repeat})\n"
    )
    head = (
        f"{'format':<8} {'MB':>6} {'msgs':>5} {'cat MB/s':>8} {'open s':>6} "
        f"{'raw MB/s':>8} {'ratio':>6} {'deser MB/s':>10} {'ratio':>6} {'warm':>5} {'ratio':>6} "
        f"{'frames MB/s':>11} {'ratio':>6} {'frames/s':>8} {'x real':>6}"
    )
    print(head)
    print("-" * len(head))
    for fmt, mb, n_msgs, n_frames, t_cat, t_open, t_raw, t_des, t_warm, t_frm in rows:
        fps = n_frames / t_frm
        print(
            f"{fmt:<8} {mb:6.1f} {n_msgs:5d} {mb / t_cat:8.0f} {t_open:6.2f} "
            f"{mb / t_raw:8.0f} {t_cat / t_raw:6.3f} {mb / t_des:10.0f} {t_cat / t_des:6.3f} "
            f"{mb / t_warm:5.0f} {t_cat / t_warm:6.3f} "
            f"{mb / t_frm:11.0f} {t_cat / t_frm:6.3f} {fps:8.1f} {fps / 10.0:6.1f}"
        )
    print(
        "\nratio = throughput / cat throughput of the same files (1.000 = as fast as cat); "
        "open s = opening the bag (type parsing, index), included in every other column; "
        "warm = deserializing again in the same open reader (deserializers already compiled); "
        "x real = frames/s over the 10 Hz sweep rate"
    )


if __name__ == "__main__":
    main()
