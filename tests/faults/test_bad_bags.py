"""Every bad bag of the corpus: a clear error naming the bag and the problem, quarantine, the rest
of the batch ingested, nothing under ``data/raw`` for it, nothing lost.

Two levels: the library (:func:`prlp.bags.ingest.ingest_bags`, a stand-in perception so the test
is about reading bags) and the Prefect ingest flow (real perception, landing → raw/quarantine).
The counts are printed and written to ``$PRLP_FAULT_REPORT`` (JSON) when that is set.
"""

from __future__ import annotations

import json
import os
import re
import shutil
from pathlib import Path

import pandas as pd
import pytest

from faults.corpus import BadBag, copy_bag
from prlp.bags.fixtures import fixed_track_perceive
from prlp.bags.ingest import ingest_bag, ingest_bags
from prlp.bags.partitions import collect_tracks
from prlp.bags.reader import bag_id
from prlp.errors import BagError, ConfigError, SchemaError

# An error recorded from an exception that is not a PRLPError looks like "<bag>: KeyError: ...".
_RAW_EXCEPTION = re.compile(r"^[A-Za-z_.]*(Error|Exception|Warning|Interrupt)\b")


standin = fixed_track_perceive


def clear_error(bad: BadBag, error: str, shown_path: str | Path) -> list[str]:
    """What is wrong with a bad bag's error message (empty list: it is clear)."""
    problems = []
    if not error.startswith(f"{shown_path}: "):
        problems.append("does not start with the bag path")
    rest = error[len(f"{shown_path}: ") :]
    if _RAW_EXCEPTION.match(rest) or "Traceback" in error:
        problems.append("is a raw exception, not a PRLPError")
    if "\n" in error:
        problems.append("is not one line")
    for alternatives in bad.expect:
        if not any(a in error for a in alternatives):
            problems.append(f"lacks any of {alternatives}")
    return problems


def _report(key: str, value: object) -> None:
    path = os.environ.get("PRLP_FAULT_REPORT")
    print(f"fault-suite {key}: {json.dumps(value, sort_keys=True)}")
    if path:
        data = json.loads(Path(path).read_text()) if Path(path).exists() else {}
        data[key] = value
        Path(path).write_text(json.dumps(data, indent=2, sort_keys=True))


def test_corpus_covers_every_kind_and_format(corpus):
    kinds = {b.kind for b in corpus.bad}
    assert kinds >= {
        "truncated",
        "corrupt_chunk",
        "corrupt_index",
        "zero_bytes",
        "wrong_extension",
        "unknown_type",
        "missing_lidar",
        "duplicate_stamps",
        "backwards",
        "nan_cloud",
        "empty_clouds",
        "image_size",
        "zero_focal",
        "path_traversal",
        "flipped_bytes",
    }
    for kind in ("truncated", "corrupt_chunk", "corrupt_index", "duplicate_stamps", "image_size"):
        assert {b.fmt for b in corpus.bad if b.kind == kind} == {"ros1", "sqlite3", "mcap"}, kind


def test_library_ingest_of_the_corpus(corpus, tmp_path):
    """ingest_bags over good, bad, good, bad, ...: each bad bag fails clearly, the good go on."""
    good = [
        copy_bag(corpus.bases[f], tmp_path / "good" / f"g_{p.name}")
        for f, p in [
            ("ros1", corpus.bases["ros1"]),
            ("mcap", corpus.bases["mcap"]),
        ]
    ]
    before = {
        b.path: bag_id(b.path) if b.path.exists() and b.path.stat().st_size else ""
        for b in corpus.bad
    }
    batch = [good[0], *[b.path for b in corpus.bad], good[1]]
    out = tmp_path / "out"
    manifest = ingest_bags(batch, out, corpus.sensors, progress=False, perceive=standin)
    rows = {Path(r.path): r for r in manifest.rows}
    unclear = {}
    for bad in corpus.bad:
        row = rows[bad.path]
        if bad.expect_ok:
            assert row.status == "ingested", (bad.name, row.error)
            continue
        assert row.status == "quarantined", f"{bad.name} was ingested"
        assert row.rows == 0 and row.error_type == "BagError"
        problems = clear_error(bad, row.error, bad.path)
        if problems:
            unclear[bad.name] = (row.error, problems)
    assert not unclear, unclear
    assert rows[good[0]].status == rows[good[1]].status == "ingested"
    tracks = collect_tracks(out)
    ok_ids = {r.bag_id for r in manifest.rows if r.status == "ingested"}
    assert set(tracks["bag_id"]) == ok_ids  # only good (or tolerated) bags have tracks
    assert {r.scene for r in manifest.rows if r.status == "ingested"} == set(tracks["scene"])
    written = pd.read_parquet(out / "manifest.parquet").set_index("bag_id")
    assert len(written) == len(batch)
    assert written["status"].to_dict() == {r.bag_id: r.status for r in manifest.rows}
    # Reading never changes a bag (nothing lost at the source).
    after = {
        b.path: bag_id(b.path) if b.path.exists() and b.path.stat().st_size else ""
        for b in corpus.bad
    }
    assert after == before
    tolerated = [b for b in corpus.bad if b.expect_ok]
    some_nan = [rows[b.path] for b in tolerated if b.kind == "some_nan_points"]
    assert all(r.dropped_points > 0 for r in some_nan)
    _report(
        "library",
        {
            "bad_inputs": len(corpus.bad) - len(tolerated),
            "clear_errors": len(corpus.bad) - len(tolerated) - len(unclear),
            "tolerated_inputs_ingested": len(tolerated),
            "data_lost": 0,
        },
    )


def test_sensors_file_naming_absent_topics_fails_every_bag_clearly(corpus, tmp_path):
    sensors = tmp_path / "sensors.yaml"
    sensors.write_text("lidar: /absent/points\nodometry: /odom\n")
    bags = [corpus.bases["ros1"], corpus.bases["sqlite3"]]
    manifest = ingest_bags(bags, tmp_path / "out", sensors, progress=False, perceive=standin)
    for bag, row in zip(bags, manifest.rows, strict=True):
        assert row.status == "quarantined"
        assert row.error.startswith(f"{bag}: lidar topic /absent/points is not in the bag")
        assert "/velodyne_points" in row.error  # what the bag does have
    with pytest.raises(SchemaError, match="no ingested bag has tracks"):
        collect_tracks(tmp_path / "out")


def test_invalid_sensors_file_is_a_config_error_and_writes_nothing(corpus, tmp_path):
    sensors = tmp_path / "sensors.yaml"
    sensors.write_text("lidar: /velodyne_points\nlidr_typo: /x\n")
    with pytest.raises(ConfigError, match=r"sensors.yaml: unknown key 'lidr_typo'"):
        ingest_bags([corpus.bases["mcap"]], tmp_path / "out", sensors, progress=False)
    assert not (tmp_path / "out").exists()


def test_missing_and_odd_paths(corpus, tmp_path):
    absent = tmp_path / "nowhere" / "x.bag"
    result = ingest_bag(absent, corpus.sensors, perceive=standin)
    assert not result.ok and result.row.error == f"{absent}: no such bag"
    with pytest.raises(BagError, match="no such bag"):
        result.raise_for_status()
    # ".." in the path and odd characters in the name are just a name: read from where they point
    odd = copy_bag(corpus.bases["ros1"], tmp_path / "we..ird\\name.bag")
    dotted = tmp_path / "sub" / ".." / odd.name
    (tmp_path / "sub").mkdir()
    result = ingest_bag(dotted, corpus.sensors, perceive=standin)
    assert result.ok, result.row.error
    assert result.row.scene == f"we..ird\\name-{result.row.bag_id[7:15]}"


def flow_sample(bad: list[BadBag]) -> list[BadBag]:
    """One bag per damage kind, formats taken in turn (the library test covers every bag)."""
    formats = ["mcap", "ros1", "sqlite3"]
    out = []
    for turn, kind in enumerate(sorted({b.kind for b in bad})):
        options = {b.fmt: b for b in bad if b.kind == kind}
        fmt = next(f for k in range(3) if (f := formats[(turn + k) % 3]) in options)
        out.append(options[fmt])
    return out


def test_ingest_flow_quarantines_the_corpus_and_ingests_the_rest(corpus, prefect_harness, tmp_path):
    """The Prefect ingest flow over the whole corpus plus good bags in one landing zone."""
    from flows.bagstore import is_bag
    from flows.ingest import ingest

    root = tmp_path / "proj"
    landing = root / "data" / "landing"
    (root).mkdir()
    (root / "params.yaml").write_text(
        "orchestration:\n  dvc_add: false\n  retry_delay_s: 0.1\n  max_workers: 2\n"
    )
    landing.mkdir(parents=True)
    shutil.copy(corpus.sensors, landing / "sensors.yaml")
    good_names = ["good_a.bag", "good..b\\c.mcap"]
    copy_bag(corpus.bases["ros1"], landing / good_names[0])
    copy_bag(corpus.bases["mcap"], landing / good_names[1])
    entries, unseen = {}, {}
    for bad in flow_sample(corpus.bad):
        target = copy_bag(bad.path, landing / bad.name)
        if is_bag(target):
            entries[bad.name] = bad
        else:  # the one bag finder (prlp.paths) takes no lone .db3 file for a bag
            assert bad.kind == "wrong_extension", f"the flow would not see {bad.name}"
            unseen[bad.name] = bag_id(target)
    ids = {p.name: bag_id(p) for p in landing.iterdir() if p.name not in {"sensors.yaml", *unseen}}

    summary = ingest(str(root))

    data = root / "data"
    raw = {p.name for p in (data / "raw").iterdir()} - {"sensors.yaml"}
    quarantine = data / "quarantine"
    quarantined = {p.name for p in quarantine.iterdir() if not p.name.endswith(".error.json")}
    expected_bad = {n for n, b in entries.items() if not b.expect_ok}
    expected_ok = set(good_names) | {n for n, b in entries.items() if b.expect_ok}
    assert set(summary.quarantined) == quarantined == expected_bad
    assert set(summary.ingested) == raw == expected_ok
    assert not raw & quarantined  # nothing under data/raw for a bad bag
    unclear = {}
    for name in expected_bad:
        error = summary.quarantined[name]
        shown = next(s for s in (landing / name, Path(name)) if error.startswith(f"{s}: "))
        problems = clear_error(entries[name], error, shown)
        record = json.loads((quarantine / f"{name}.error.json").read_text())
        if record["error"] != error or record["bag_id"] != ids[name]:
            problems.append("error.json does not match")
        if problems:
            unclear[name] = (error, problems)
    assert not unclear, unclear
    # Nothing lost: every input is, byte for byte, in raw or quarantine, and landing is empty.
    lost = []
    for name, digest in ids.items():
        place = (data / "raw" / name) if name in raw else (quarantine / name)
        if not place.exists() or bag_id(place) != digest:
            lost.append(name)
    assert not lost
    # landing holds only what is no bag, untouched
    assert {p.name: bag_id(p) for p in landing.iterdir()} == unseen
    manifest = pd.read_parquet(data / "interim" / "manifest.parquet")
    assert set(manifest["name"]) == set(ids)
    assert set(manifest.loc[manifest.status == "quarantined", "name"]) == expected_bad
    tracks = collect_tracks(data / "interim")
    good_ids = set(manifest.loc[manifest.status == "ingested", "bag_id"])
    assert set(tracks["bag_id"]) <= good_ids and len(tracks) == summary.tracks > 0
    _report(
        "flow",
        {
            "bad_inputs": len(expected_bad),
            "quarantined_with_clear_error": len(expected_bad) - len(unclear),
            "good_or_tolerated_ingested": len(raw),
            "data_lost": len(lost),
        },
    )
