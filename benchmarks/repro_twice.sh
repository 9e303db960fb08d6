#!/usr/bin/env bash
# Determinism check of the DVC pipeline: two full `dvc repro` runs, each in its own fresh clone
# (a new git repository holding the repository's dvc.yaml, params.yaml and code, in a different
# directory), then a byte comparison of the two dvc.lock files (target: identical) and, to say
# where they differ, a comparison of every hash recorded in them.
#
#   benchmarks/repro_twice.sh            # the test slice (2 KITTI sequences, 1 VCI-DUT clip), fast params
#   benchmarks/repro_twice.sh --full     # the repository's params.yaml on the whole public data (slow)
#   KEEP=1 benchmarks/repro_twice.sh     # keep the two clones for inspection
#
# Prints one line per differing hash and a summary; exits 1 unless the two dvc.lock are identical.
set -euo pipefail
cd "$(dirname "$0")/.."
export DVC_NO_ANALYTICS=1
exec nice -n 10 .venv/bin/python - "$@" <<'PY'
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, "tests")
from dvc_harness import FAST, make_shared_slice, new_project  # noqa: E402

import yaml  # noqa: E402

from prlp.paths import shared_data_dir  # noqa: E402


def lock_hashes(root: Path) -> dict[str, dict[str, str]]:
    """``{stage: {"deps|outs:path": md5}}`` of a dvc.lock."""
    stages = yaml.safe_load((root / "dvc.lock").read_text())["stages"]
    return {
        name: {
            f"{kind}:{entry['path']}": str(entry.get("md5", ""))
            for kind in ("deps", "outs")
            for entry in body.get(kind, [])
        }
        for name, body in stages.items()
    }


full = "--full" in sys.argv[1:]
base = Path(tempfile.mkdtemp(prefix="prlp-repro-twice-"))
shared = shared_data_dir() if full else make_shared_slice(shared_data_dir(), base / "shared")
locks, texts, seconds = [], [], []
# both clones first, from the same files (others may be editing the repository meanwhile)
projects = [new_project(base / n, shared, overrides={} if full else FAST) for n in ("a", "b")]
for name, project in zip(("clone-a", "clone-b"), projects, strict=True):
    start = time.perf_counter()
    project.dvc("repro", timeout=24 * 3600)
    seconds.append(time.perf_counter() - start)
    locks.append(lock_hashes(project.root))
    texts.append((project.root / "dvc.lock").read_bytes())
    print(f"{name}: dvc repro {seconds[-1]:.0f} s ({project.root})", flush=True)

a, b = locks
differ = []
same = 0
for stage in sorted(set(a) | set(b)):
    for path in sorted(set(a.get(stage, {})) | set(b.get(stage, {}))):
        ha, hb = a.get(stage, {}).get(path), b.get(stage, {}).get(path)
        if ha == hb:
            same += 1
        else:
            differ.append((stage, path, ha, hb))
print()
print(f"{'stage':<24} {'dep/out':<52} {'clone-a':<36} clone-b")
for stage, path, ha, hb in differ:
    print(f"{stage:<24} {path:<52} {ha!s:<36} {hb}")
identical = texts[0] == texts[1]
print(f"\n{same} hashes identical, {len(differ)} different, over {len(set(a) | set(b))} stages")
print(f"dvc.lock byte-identical: {'yes' if identical else 'NO'} ({len(texts[0])} bytes)")
if not os.environ.get("KEEP"):
    shutil.rmtree(base, ignore_errors=True)
sys.exit(0 if identical else 1)
PY
