"""Probes of issues 15 and 17 on the ingest, each a test that failed before the change.

Library and CLI level (``prlp ingest``), real bags written on the fly (rosbags), a perception
stand-in where the test is about bag handling and the real perception where it is about the CLI:

* integrity: 2,000 flipped bytes in the middle of an mcap bag (with and without recorded CRCs)
  are quarantined with the reason;
* only bad input is quarantined: a bug or an I/O error raises, with its own type, and commits
  nothing for that bag;
* exit codes: 0 all good, 4 (``EXIT_PARTIAL``) some bag quarantined, 1 missing path (nothing
  written);
* one store: merge by bag id (a second batch keeps the first), a lock on OUTDIR (two
  concurrent runs give a consistent store), stale temporaries removed, a bag whose id and
  ingest params are unchanged is not read again;
* unique scenes (``x.bag`` + ``x.mcap``) and a validated merged table;
* paths from data never escape their folder.
"""

from __future__ import annotations

import errno
import os
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from faults.corpus import copy_bag
from prlp.bags.fixtures import fixed_track_perceive, flip_bytes, make_bag, record_mcap_crcs
from prlp.bags.ingest import ingest_bag, ingest_bags
from prlp.bags.partitions import (
    PartitionStore,
    collect_tracks,
    ingest_key,
    inside,
    scene_id,
)
from prlp.bags.reader import bag_id
from prlp.config import IngestParams
from prlp.errors import EXIT_PARTIAL, InputError, PRLPError, SchemaError

REPO = Path(__file__).resolve().parents[2]


def _ingest(paths, out, **kw):
    return ingest_bags(paths, out, progress=False, perceive=fixed_track_perceive, **kw)


# ----------------------------------------------------------------------------- integrity
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_mcap_with_2000_flipped_bytes_in_the_middle_is_quarantined(corpus, tmp_path, seed):
    """#17.7: a synthetic drive (LiDAR + JPEG camera) damaged in its middle; no CRCs recorded:
    the plausibility checks of the decoded data catch it."""
    bag = copy_bag(corpus.bases["mcap"], tmp_path / "flipped.mcap")
    flip_bytes(bag, 2000, seed=seed)
    result = ingest_bag(bag, corpus.sensors, perceive=fixed_track_perceive)
    assert result.row.status == "quarantined", "a corrupt bag was ingested as good"
    assert result.row.error.startswith(f"{bag}: ")
    assert any(w in result.row.error for w in ("corrupt", "implausible", "NaN", "cannot"))


def test_recorded_mcap_crcs_are_checked(tmp_path):
    """#17.7: where the writer recorded chunk CRCs, a flipped byte is a CRC mismatch."""
    bag = make_bag(tmp_path / "crc.mcap", "mcap", sweeps=8, camera_hz=10.0, compressed=True)
    record_mcap_crcs(bag)
    assert ingest_bag(bag, None, perceive=fixed_track_perceive).ok  # the CRCs are right
    flip_bytes(bag, 2000)
    result = ingest_bag(bag, None, perceive=fixed_track_perceive)
    assert result.row.status == "quarantined"
    assert "corrupt chunk at byte" in result.row.error and "CRC mismatch" in result.row.error


def test_implausible_points_quarantine_the_bag(tmp_path):
    """#17.7: finite but absurd coordinates (corrupt floats) are not tracks."""
    import numpy as np

    from prlp.bags.fixtures import default_cloud

    def huge(k: int) -> np.ndarray:
        pts = default_cloud(k)
        if k == 3:
            pts[7, 1] = 3.0e20
        return pts

    bag = make_bag(tmp_path / "huge.bag", "ros1", cloud=huge)
    result = ingest_bag(bag, None, perceive=fixed_track_perceive)
    assert result.row.status == "quarantined"
    assert "/velodyne_points message 3: 1 implausible point(s) beyond 1000 m" in result.row.error


# ------------------------------------------------------------- only bad input is quarantined
def test_a_bug_raises_with_its_type_and_commits_nothing_for_the_bag(tmp_path):
    """#15.2: an exception that is not the bag's propagates (a type, not a string)."""
    good = make_bag(tmp_path / "good.bag", "ros1")
    other = make_bag(tmp_path / "other.mcap", "mcap", sweeps=6)
    out = tmp_path / "out"
    _ingest([good], out)

    def buggy(frames, params, *, scene, dataset):
        raise KeyError("bug")

    with pytest.raises(KeyError, match="bug"):
        ingest_bags([other], out, progress=False, perceive=buggy)
    manifest = pd.read_parquet(out / "manifest.parquet")
    assert list(manifest["name"]) == ["good.bag"]  # nothing recorded for other.mcap
    _ingest([other], out)  # fixed: the next run ingests it
    assert sorted(pd.read_parquet(out / "manifest.parquet")["status"]) == ["ingested"] * 2


def test_an_io_error_is_not_a_bad_bag(tmp_path):
    """#15.2: an I/O error (EIO) is the machine's: it raises, the bag is not quarantined."""
    from prlp.bags.reader import transient

    bag = make_bag(tmp_path / "io.bag", "ros1")

    def flaky(frames, params, *, scene, dataset):
        raise OSError(errno.EIO, "Input/output error")

    with pytest.raises(OSError, match="Input/output"):
        ingest_bag(bag, None, perceive=flaky)
    assert transient(OSError(errno.EIO, "x")) and transient(TimeoutError())
    assert not transient(OSError(errno.EINVAL, "bad seek in a corrupt index"))


# ----------------------------------------------------------------------------- exit codes
def _cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.run(
        [sys.executable, "-m", "prlp.cli", *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        check=False,
    )


def test_cli_ingest_exit_codes(tmp_path):
    """#17.3: 0 all good, 4 some bag quarantined (also when every bag is), 1 missing path."""
    good = make_bag(tmp_path / "g.bag", "ros1", sweeps=3)
    bad = tmp_path / "bad.bag"
    bad.write_bytes(good.read_bytes()[:5000])
    out = tmp_path / "out"
    ok = _cli("ingest", str(good), "-o", str(out), "--no-progress", cwd=tmp_path)
    assert ok.returncode == 0, ok.stderr
    assert "from 1 new bag(s) (0 already ingested)" in ok.stdout
    again = _cli("ingest", str(good), "-o", str(out), "--no-progress", cwd=tmp_path)
    assert again.returncode == 0, again.stderr
    assert "up to date, 1 bag(s) already ingested; nothing written" in again.stdout
    some = _cli("ingest", str(good), str(bad), "-o", str(out), "--no-progress", cwd=tmp_path)
    assert some.returncode == EXIT_PARTIAL, some.stderr
    assert f"quarantined: {bad}: cannot open bag" in some.stderr
    every = _cli("ingest", str(bad), "-o", str(tmp_path / "o2"), "--no-progress", cwd=tmp_path)
    assert every.returncode == EXIT_PARTIAL, every.stderr
    missing = _cli("ingest", str(tmp_path / "absent.bag"), "-o", str(tmp_path / "o3"), cwd=tmp_path)
    assert missing.returncode == 1 and "absent.bag: no such bag" in missing.stderr
    assert not (tmp_path / "o3").exists()


# ----------------------------------------------------------------------------- one store
def test_a_second_batch_merges_by_bag_id_and_unchanged_bags_are_not_read(tmp_path):
    """#17.5 + #15.1: the first batch is kept; a bag already ingested is not read again."""
    a = make_bag(tmp_path / "a.bag", "ros1")
    b = make_bag(tmp_path / "b.mcap", "mcap", sweeps=6)
    out = tmp_path / "out"
    _ingest([a], out)
    reads = []

    def counting(frames, params, *, scene, dataset):
        reads.append(scene)
        return fixed_track_perceive(frames, params, scene=scene, dataset=dataset)

    run = ingest_bags([a, b], out, progress=False, perceive=counting)
    assert reads == [scene_id(b, bag_id(b))] and run.reused == {bag_id(a)}
    manifest = pd.read_parquet(out / "manifest.parquet")
    assert sorted(manifest["name"]) == ["a.bag", "b.mcap"]
    assert len(collect_tracks(out)) == 5 + 6
    # other ingest params: the bag is read again, once
    reads.clear()
    params = IngestParams(max_range_m=10.0)
    ingest_bags([a], out, params=params, progress=False, perceive=counting)
    ingest_bags([a], out, params=params, progress=False, perceive=counting)
    assert reads == [scene_id(a, bag_id(a))]
    keys = pd.read_parquet(out / "manifest.parquet").set_index("name")["ingest_key"]
    assert keys["a.bag"] == ingest_key(params) != keys["b.mcap"] == ingest_key(IngestParams())


def test_same_stem_in_two_formats_gives_unique_scenes_and_a_valid_table(tmp_path):
    """#17 duplicate rows: x.bag + x.mcap (different drives, same name) in one store."""
    x1 = make_bag(tmp_path / "x.bag", "ros1")
    x2 = make_bag(tmp_path / "x.mcap", "mcap", sweeps=6)
    out = tmp_path / "out"
    _ingest([x1], out)
    _ingest([x2], out)
    tracks = collect_tracks(out)
    assert tracks["scene"].nunique() == 2 and tracks["track_id"].nunique() == 2
    assert not tracks.duplicated(["track_id", "frame"]).any()


def test_stale_temporaries_are_removed_by_the_next_run(tmp_path):
    """#17.5: hidden temp files of a killed run are cleaned (the lock file stays)."""
    a = make_bag(tmp_path / "a.bag", "ros1")
    out = tmp_path / "out"
    _ingest([a], out)
    stale = [
        out / ".manifest.parquet.k1ll3d.parquet",
        out / "tracks" / ".0123abcd.parquet.zz9xq.parquet",
    ]
    for path in stale:
        path.write_bytes(b"PAR1 half written")
    _ingest([a], out)
    assert not any(p.exists() for p in stale)
    assert [p.name for p in out.iterdir() if p.name.startswith(".")] == [".ingest.lock"]


def test_a_held_lock_blocks_a_second_writer(tmp_path):
    """#17.5: one writer at a time per OUTDIR."""
    from filelock import FileLock

    a = make_bag(tmp_path / "a.bag", "ros1")
    out = tmp_path / "out"
    out.mkdir()
    with FileLock(str(out / ".ingest.lock")), pytest.raises(PRLPError, match="another ingest"):
        _ingest([a], out, params=IngestParams(lock_timeout_s=0.2))
    assert not (out / "manifest.parquet").exists()


def test_two_concurrent_cli_runs_into_one_outdir_give_a_consistent_store(tmp_path):
    """#17.5: two `prlp ingest` processes into one OUTDIR: both batches, every partition
    matching the manifest (before: tracks of one run with the manifest of the other)."""
    bags = [
        make_bag(
            tmp_path / "in" / f"d{i}.{'bag' if i % 2 else 'mcap'}",
            "ros1" if i % 2 else "mcap",
            sweeps=4 + i,
        )
        for i in range(4)
    ]
    out = tmp_path / "out"
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    procs = [
        subprocess.Popen(
            [
                sys.executable,
                "-m",
                "prlp.cli",
                "ingest",
                *map(str, pair),
                "-o",
                str(out),
                "--no-progress",
            ],
            cwd=tmp_path,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for pair in (bags[:2], bags[2:])
    ]
    for proc in procs:
        _, err = proc.communicate(timeout=300)
        assert proc.returncode == 0, err
    manifest = pd.read_parquet(out / "manifest.parquet")
    assert sorted(manifest["bag_id"]) == sorted(bag_id(b) for b in bags)
    tracks = collect_tracks(out)  # checks every partition's ingest key against the manifest
    assert set(tracks["bag_id"]) <= set(manifest["bag_id"])


def test_collect_tracks_refuses_a_partition_that_disagrees_with_the_manifest(tmp_path):
    """An interrupted re-ingest (partition replaced, manifest not yet) is not read as good."""
    a = make_bag(tmp_path / "a.bag", "ros1")
    out = tmp_path / "out"
    _ingest([a], out)
    store = PartitionStore(out)
    tracks = collect_tracks(out)
    store.write_partition(bag_id(a), "another-key", tracks)
    with pytest.raises(SchemaError, match="partition and manifest disagree"):
        collect_tracks(out)
    with pytest.raises(InputError, match="not a tracks partition store"):
        collect_tracks(tmp_path)


def test_collect_tracks_reads_through_a_link_to_the_partitions(tmp_path):
    """The pipeline reads data/external/bags, a link to data/interim/tracks."""
    a = make_bag(tmp_path / "a.bag", "ros1")
    out = tmp_path / "interim"
    _ingest([a], out)
    link = tmp_path / "external" / "bags"
    link.parent.mkdir()
    link.symlink_to(os.path.relpath(out / "tracks", link.parent))
    pd.testing.assert_frame_equal(collect_tracks(link), collect_tracks(out))


# ----------------------------------------------------------------------------- paths
def test_paths_from_data_are_resolved_inside_their_folder(tmp_path):
    """#17.4: a manifest path never becomes a write target outside its folder."""
    from flows.bagstore import Layout, stored_path
    from prlp.config import OrchestrationParams

    with pytest.raises(InputError, match="escapes its folder"):
        inside(tmp_path, "../../outside/evil.bag")
    with pytest.raises(InputError, match="escapes its folder"):
        inside(tmp_path, "/etc/passwd")
    layout = Layout.from_params(tmp_path, OrchestrationParams())
    target = stored_path(layout, "ingested", "../../outside/evil.bag", "evil.bag")
    assert target == (tmp_path / "data" / "raw" / "evil.bag").resolve()
    target = stored_path(layout, "quarantined", "data/raw/x.bag", "../../../x.bag")
    assert target == (tmp_path / "data" / "quarantine" / "x.bag").resolve()


def test_the_ingest_key_counts_the_detector_by_its_bytes_not_its_path(tmp_path):
    """The same ONNX file in two clones gives one key; other bytes another; none is refused."""
    from prlp.bags.partitions import ingest_key
    from prlp.config import IngestParams
    from prlp.errors import ConfigError

    one, two = tmp_path / "a" / "det.onnx", tmp_path / "b" / "det.onnx"
    for path in (one, two):
        path.parent.mkdir()
        path.write_bytes(b"detector v1")
    key = ingest_key(IngestParams(onnx_model=str(one)))
    assert key == ingest_key(IngestParams(onnx_model=str(two))) != ingest_key(IngestParams())
    two.write_bytes(b"detector v2")
    assert ingest_key(IngestParams(onnx_model=str(two))) != key
    with pytest.raises(ConfigError, match="no such ONNX detector file") as info:
        ingest_key(IngestParams(onnx_model=str(tmp_path / "missing.onnx")))
    assert "missing.onnx" in str(info.value)
