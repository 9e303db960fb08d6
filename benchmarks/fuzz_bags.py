"""Bounded fuzzing of bag decoding: any input must read fine or fail with the project's own error.

Run (CI-optional, a few minutes, low priority)::

    nice -n 10 .venv/bin/python benchmarks/fuzz_bags.py --seconds 150

The target writes the fuzzed bytes as a ROS 1 ``.bag`` file, or as the storage file of a ROS 2
bag folder (mcap or sqlite3, with a valid ``metadata.yaml``), then reads it the way ingest does
(:func:`prlp.bags.reader.bag_info` and every frame of :func:`prlp.bags.stream.iter_frames`).
A :class:`~prlp.errors.PRLPError` is the expected answer to a bad input; any other exception is a
*finding* (saved under ``--out/findings`` with its traceback). Seeds are small valid bags of all
three formats (:func:`prlp.bags.fixtures.make_bag`).

With ``atheris`` installed (``pip install atheris``: Python 3.11 wheels exist) the fuzzing is
coverage-guided (libFuzzer, rosbags and prlp.bags instrumented); without it a seeded random
mutator (bit flips, byte runs, truncation, splices, length-field edits) runs for the same time.
The table printed at the end gives iterations, inputs per second, outcomes and findings.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import resource
import shutil
import struct
import subprocess
import sys
import tempfile
import time
import traceback
from pathlib import Path

FORMATS = ("ros1", "mcap", "sqlite3")
STATS: dict[str, object] = {"iterations": 0, "ok": 0, "prlp_error": 0, "findings": 0, "kinds": {}}


def _cloud(k: int):
    import numpy as np

    rng = np.random.default_rng(k)
    pts = rng.normal(0, 3, (16, 4)).astype(np.float32)
    pts[:, 0] += 8
    return pts


def make_seeds(out: Path) -> dict[str, Path]:
    """Small valid bags of every format; returns format → the file the fuzzer mutates."""
    from prlp.bags.fixtures import make_bag

    seeds = {}
    for fmt in FORMATS:
        bag = make_bag(
            out / ("seed.bag" if fmt == "ros1" else f"seed_{fmt}"),
            fmt,
            sweeps=2,
            camera_hz=10.0,
            compressed=True,
            odom_hz=10.0,
            cloud=_cloud,
        )
        seeds[fmt] = (
            bag
            if bag.is_file()
            else next(p for p in bag.iterdir() if p.suffix in (".mcap", ".db3"))
        )
    return seeds


class Target:
    """Writes an input where a bag is expected and reads it like ingest does."""

    def __init__(self, work: Path, seeds: dict[str, Path], findings: Path) -> None:
        self.work = work
        self.findings = findings
        self.paths: dict[str, Path] = {}
        for fmt, storage in seeds.items():
            if fmt == "ros1":
                self.paths[fmt] = work / "fuzz.bag"
                continue
            folder = work / f"fuzz_{fmt}"
            shutil.copytree(storage.parent, folder)
            self.paths[fmt] = folder / storage.name

    def bag_of(self, fmt: str) -> Path:
        path = self.paths[fmt]
        return path if fmt == "ros1" else path.parent

    def __call__(self, data: bytes) -> None:
        from prlp.bags.reader import bag_info
        from prlp.bags.stream import iter_frames
        from prlp.errors import PRLPError

        if not data:
            return
        fmt = FORMATS[data[0] % 3]
        self.paths[fmt].write_bytes(data[1:])
        bag = self.bag_of(fmt)
        STATS["iterations"] = int(STATS["iterations"]) + 1
        try:
            bag_info(bag)
            for _ in iter_frames(bag):
                pass
            STATS["ok"] = int(STATS["ok"]) + 1
        except PRLPError as exc:
            STATS["prlp_error"] = int(STATS["prlp_error"]) + 1
            if str(bag) not in str(exc):
                self._finding(data, f"PRLPError not naming the bag: {exc}", "")
        except Exception as exc:  # a finding: not the project's own error
            self._finding(data, f"{type(exc).__name__}: {exc}"[:300], traceback.format_exc())
        if int(STATS["iterations"]) % 50 == 0:
            self.flush()

    def _finding(self, data: bytes, what: str, trace: str) -> None:
        STATS["findings"] = int(STATS["findings"]) + 1
        kind = what.split(":")[0]
        kinds = STATS["kinds"]
        assert isinstance(kinds, dict)
        if kind not in kinds:  # keep one example of each kind
            digest = hashlib.sha1(data).hexdigest()[:12]
            (self.findings / f"{digest}.bin").write_bytes(data)
            (self.findings / f"{digest}.txt").write_text(f"{what}\n\n{trace}")
            kinds[kind] = {"count": 0, "example": digest, "message": what}
        kinds[kind]["count"] += 1
        self.flush()

    def flush(self) -> None:
        (self.findings.parent / "stats.json").write_text(json.dumps(STATS, indent=2))


def _mutate(rng, data: bytes, pool: list[bytes]) -> bytes:
    """One random mutation of ``data`` (the fallback when atheris is absent)."""
    buf = bytearray(data)
    op = rng.integers(0, 7)
    if not buf:
        return bytes(rng.integers(0, 256, 64, dtype="uint8"))
    i = int(rng.integers(0, len(buf)))
    if op == 0:  # bit flips
        for _ in range(int(rng.integers(1, 9))):
            j = int(rng.integers(0, len(buf)))
            buf[j] ^= 1 << int(rng.integers(0, 8))
    elif op == 1:  # a run of random bytes
        n = int(rng.integers(1, 64))
        buf[i : i + n] = rng.integers(0, 256, n, dtype="uint8").tobytes()
    elif op == 2:  # truncation
        del buf[i:]
    elif op == 3:  # delete a block
        del buf[i : i + int(rng.integers(1, 512))]
    elif op == 4:  # splice from another input
        other = pool[int(rng.integers(0, len(pool)))]
        j = int(rng.integers(0, max(1, len(other))))
        buf[i:] = other[j : j + int(rng.integers(1, 4096))]
    elif op == 5:  # interesting integers in a length field
        value = [0, 1, 0x7F, 0xFF, 0xFFFF, 0x7FFFFFFF, 0xFFFFFFFF, 1 << 40][int(rng.integers(0, 8))]
        if i + 8 <= len(buf):
            buf[i : i + 8] = struct.pack("<Q", value & 0xFFFFFFFFFFFFFFFF)
    else:  # duplicate a block
        n = int(rng.integers(1, 256))
        buf[i:i] = buf[i : i + n]
    return bytes(buf)


def worker(args: argparse.Namespace) -> None:
    """Run the fuzzer in this process until the time budget is spent."""
    # Damaged length fields make readers allocate: cap memory so they fail instead of swapping.
    limit = args.memory_mb * 1024 * 1024
    resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
    out = Path(args.out)
    findings = out / "findings"
    findings.mkdir(parents=True, exist_ok=True)
    seeds = {fmt: Path(p) for fmt, p in json.loads(args.seeds).items()}
    work = Path(tempfile.mkdtemp(prefix="fuzz-work-", dir=out))
    target = Target(work, seeds, findings)
    pool = [bytes([i]) + seeds[f].read_bytes() for i, f in enumerate(FORMATS)]
    STATS["engine"] = args.engine
    if args.engine == "atheris":
        import atheris

        with atheris.instrument_imports(include=["rosbags", "prlp.bags"]):
            import prlp.bags.reader
            import prlp.bags.stream  # noqa: F401
        corpus = out / "corpus"
        corpus.mkdir(exist_ok=True)
        for i, data in enumerate(pool):
            (corpus / f"seed{i}").write_bytes(data)
        atheris.Setup(
            [
                sys.argv[0],
                f"-max_total_time={args.seconds}",
                "-timeout=20",
                f"-rss_limit_mb={args.memory_mb}",
                f"-seed={args.seed}",
                "-max_len=200000",
                str(corpus),
            ],
            target,
        )
        atheris.Fuzz()
        return
    import numpy as np

    rng = np.random.default_rng(args.seed)
    deadline = time.monotonic() + args.seconds
    for data in pool:
        target(data)
    while time.monotonic() < deadline:
        base = pool[int(rng.integers(0, len(pool)))]
        data = base
        for _ in range(int(rng.integers(1, 4))):
            data = _mutate(rng, data, pool)
        target(data[:1] + data[1:] if data else base)
    target.flush()


def main() -> None:
    """Make seeds, run the worker with a time budget, print the results table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=int, default=150, help="Fuzzing time budget (s).")
    parser.add_argument("--seed", type=int, default=42)
    parser.add_argument("--out", default=None, help="Output folder (default: a temp folder).")
    parser.add_argument("--engine", choices=("auto", "atheris", "random"), default="auto")
    parser.add_argument("--memory-mb", type=int, default=3072)
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--seeds", default="", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        worker(args)
        return
    if args.engine == "auto":
        try:
            import atheris  # noqa: F401

            args.engine = "atheris"
        except ImportError:
            args.engine = "random"
    out = Path(args.out or tempfile.mkdtemp(prefix="prlp-fuzz-"))
    out.mkdir(parents=True, exist_ok=True)
    seeds = make_seeds(out / "seeds")
    t0 = time.monotonic()
    proc = subprocess.run(
        [sys.executable, __file__, "--worker", "--engine", args.engine, "--seconds",
         str(args.seconds), "--seed", str(args.seed), "--out", str(out), "--memory-mb",
         str(args.memory_mb), "--seeds", json.dumps({k: str(v) for k, v in seeds.items()})],
        capture_output=True, text=True, env={**os.environ, "PYTHONHASHSEED": "0"},
    )  # fmt: skip
    wall = time.monotonic() - t0
    stats = json.loads((out / "stats.json").read_text()) if (out / "stats.json").exists() else {}
    done = [ln for ln in proc.stderr.splitlines() if ln.startswith("Done ")]
    iterations = int(done[-1].split()[1]) if done else int(stats.get("iterations", 0))
    rows = [
        ("engine", args.engine),
        ("time budget (s)", args.seconds),
        ("wall time (s)", f"{wall:.0f}"),
        ("iterations", iterations),
        ("inputs/s", f"{iterations / max(wall, 1e-9):.1f}"),
        ("read fine", stats.get("ok", 0)),
        ("clear PRLPError", stats.get("prlp_error", 0)),
        ("findings (other exceptions)", stats.get("findings", 0)),
        ("worker exit code", proc.returncode),
    ]
    print("| fuzz_bags | value |\n|---|---|")
    for name, value in rows:
        print(f"| {name} | {value} |")
    for kind, info in (stats.get("kinds") or {}).items():
        print(f"finding {kind}: {info['count']}x, e.g. {info['example']}: {info['message']}")
    if proc.returncode not in (0,) and not done:
        print(proc.stderr[-3000:])
    print(f"outputs in {out}")


if __name__ == "__main__":
    main()
