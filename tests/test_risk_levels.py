"""Level discovery: naming verdict, reference definition, stability, minimum data."""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from threadpoolctl import threadpool_limits

from prlp.config import ClusteringParams, NamingParams
from prlp.errors import InputError
from prlp.io import write_parquet
from prlp.risk.definition import DEFINITION_FORMAT, read_definition
from prlp.risk.level_model import fit_level_model
from prlp.risk.levels import discover_levels
from prlp.risk.naming import STATE_COLUMNS
from prlp.risk.synthetic import crossing_features

FAST = ClusteringParams(k_min=4, k_max=4, method="kpca_kmc", stability_resamples=4)


@pytest.fixture(autouse=True, scope="module")
def _one_thread() -> Iterator[None]:
    with threadpool_limits(limits=1):
        yield


@pytest.fixture(scope="module")
def features() -> pd.DataFrame:
    return crossing_features(60, frames=20, seed=5)


@pytest.fixture(scope="module")
def found(features: pd.DataFrame):
    return discover_levels(features, FAST, seed=0, naming=NamingParams())


def test_description_has_naming_verdict_and_stability(found) -> None:
    desc = found.describe()
    naming = desc["naming"]
    assert isinstance(naming["ok"], bool)
    assert naming["ok"] == (naming["missing"] == [])
    assert "Dangerous: TTC <=" in naming["rule"]
    stab = desc["stability"]
    assert stab["resamples"] == 4 and stab["group_by"] == "scene"
    assert len(stab["ari"]["values"]) == 4
    assert -1.0 <= stab["ari"]["mean"] <= 1.0
    assert 0.0 <= stab["level_agreement"]["mean"] <= 1.0


def test_a_collapsed_method_has_a_null_silhouette_and_the_description_is_json(found) -> None:
    # Spectral clustering can collapse to one cluster on a night's data: its silhouette is NaN,
    # which strict JSON cannot hold (the cluster stage wrote nothing and the nightly run failed).
    from dataclasses import replace

    nan = float("nan")
    collapsed = replace(
        found,
        silhouettes={kind: {**v, "sc": nan} for kind, v in found.silhouettes.items()},
        naming={**found.naming, "candidates": {"sc": {"silhouette": nan, "missing": []}}},
    )
    desc = json.loads(json.dumps(collapsed.describe(), allow_nan=False))
    assert desc["silhouette"]["sc"] is None and desc["silhouette_standardised"]["sc"] is None
    assert desc["naming"]["candidates"]["sc"]["silhouette"] is None
    assert desc["silhouette"][desc["method"]] == found.silhouettes["own"][found.selection.method]


def test_guard_failure_is_reported_not_hidden(features: pd.DataFrame) -> None:
    # with "low TTC" meaning below 0.1 s, no cluster can be Dangerous or Alert
    strict = NamingParams(ttc_low_s=0.1, ttc_high_s=0.1)
    result = discover_levels(features, FAST.model_copy(update={"stability_resamples": 0}), 0,
                             naming=strict)  # fmt: skip
    assert result.naming["ok"] is False
    assert {"Dangerous", "Alert"} <= set(result.naming["missing"])


def test_definition_is_versioned_and_round_trips(found) -> None:
    definition = found.definition("synthetic")
    assert definition["format"] == DEFINITION_FORMAT
    assert len(definition["version"]) == 16
    assert definition["names"] == found.names["all"]
    again = json.loads(json.dumps(found.describe() | {"definition": definition}))
    assert read_definition(again) == definition
    # the version is a content hash: same levels, same version; other levels, another
    assert found.definition("other")["version"] == definition["version"]


def test_reclustering_is_aligned_to_the_reference(features: pd.DataFrame, found) -> None:
    definition = found.definition()
    states = features[list(STATE_COLUMNS)].to_numpy()
    half = features["scene"].isin(["scene0", "scene1", "scene2", "scene3"]).to_numpy()
    model = fit_level_model(states[half], FAST, 4, "kpca_kmc", 7, NamingParams(), definition)
    predicted = model.predict(states)
    # levels of a re-clustering on part of the scenes mostly agree with the reference's
    assert np.mean(predicted == found.labels["level"].to_numpy()) > 0.6


@pytest.mark.parametrize("method", ["kpca_kmc", "tiered"])
def test_new_states_take_the_level_of_the_nearest_training_state(
    features: pd.DataFrame, method: str
) -> None:
    states = features[list(STATE_COLUMNS)].to_numpy()
    model = fit_level_model(states, FAST, 4, method, 3, NamingParams())
    # a training state keeps its own cluster
    np.testing.assert_array_equal(model.clusters(states), model.clusterer.labels_)
    # a state unlike any seen (far beyond the training range) takes its nearest one's cluster,
    # not whatever centre lies nearest the RBF embedding's origin
    far = states[:5] + np.array([40.0, 0, 0, 0, 0])
    z = model.clusterer.scaler_.transform(states)
    nearest = np.argmin(
        ((model.clusterer.scaler_.transform(far)[:, None] - z[None]) ** 2).sum(axis=2), axis=1
    )
    np.testing.assert_array_equal(model.clusters(far), model.clusterer.labels_[nearest])
    assert np.all(model.nearest_distance(states[:50]) == 0)
    assert np.all(model.nearest_distance(far) > 1.0)


def test_too_few_states_is_a_one_line_error_naming_the_file(features: pd.DataFrame) -> None:
    tiny = features.iloc[:12]
    with pytest.raises(InputError, match=r"tiny\.parquet: only 12 states; need at least 20"):
        discover_levels(tiny, FAST, 0, min_per_cluster=5, source="tiny.parquet")


def _prlp(*args: str | Path, cwd: Path) -> subprocess.CompletedProcess[str]:
    """The real CLI in ``cwd`` (no params.yaml there: the built-in defaults apply)."""
    exe = Path(sys.executable).with_name("prlp")
    return subprocess.run(
        [str(exe), *map(str, args)], capture_output=True, text=True, cwd=cwd, timeout=300
    )


def _one_error_line(proc: subprocess.CompletedProcess[str], *needles: str) -> None:
    assert proc.returncode != 0
    assert "Traceback" not in proc.stderr
    errors = [line for line in proc.stderr.splitlines() if line.startswith("prlp: error")]
    assert len(errors) == 1, proc.stderr
    assert errors[0].startswith("prlp: error: "), errors[0]  # a PRLPError, not a raw ValueError
    for needle in needles:
        assert needle in errors[0], errors[0]


def test_cli_cluster_and_train_refuse_tiny_inputs(tmp_path: Path, features: pd.DataFrame) -> None:
    path = tmp_path / "tiny.features.parquet"
    write_parquet(features.iloc[:12], path)
    proc = _prlp("risk", "cluster", path, "-o", tmp_path / "c.json", cwd=tmp_path)
    _one_error_line(proc, "tiny.features.parquet", "only 12 states")
    assert not (tmp_path / "c.json").exists()

    # train on labels of one level only: a one-line error naming the file
    small = features.iloc[:200].reset_index(drop=True)
    fpath = tmp_path / "small.features.parquet"
    write_parquet(small, fpath)
    labels = small[["track_id", "frame"]].assign(level="Jointly Safe", level_ttc="Jointly Safe")
    write_parquet(labels, tmp_path / "c.labels.parquet")
    (tmp_path / "c.json").write_text("{}")
    proc = _prlp("risk", "train", fpath, "--clusters", tmp_path / "c.json", "-o", tmp_path / "m",
                 cwd=tmp_path)  # fmt: skip
    _one_error_line(proc, "small.features.parquet", "1 risk level(s)")

    # fewer scenes than folds
    one_scene = small.assign(scene="only")
    write_parquet(one_scene, fpath)
    labels["level"] = np.where(np.arange(len(labels)) % 2, "Dangerous", "Jointly Safe")
    write_parquet(labels, tmp_path / "c.labels.parquet")
    proc = _prlp("risk", "train", fpath, "--clusters", tmp_path / "c.json", "-o", tmp_path / "m",
                 cwd=tmp_path)  # fmt: skip
    _one_error_line(proc, "small.features.parquet", "only 1 scene(s) for 5 folds")


def test_discovery_aligned_to_a_reference_keeps_its_names(features: pd.DataFrame, found) -> None:
    definition = found.definition("synthetic")
    # the reference's names deliberately permuted: alignment must copy them, not re-derive them
    permuted = dict(definition, names=list(reversed(definition["names"])), version="v-test")
    params = FAST.model_copy(update={"stability_resamples": 0})
    again = discover_levels(features, params, 0, reference=permuted, naming=NamingParams())
    assert again.names["all"] == permuted["names"]
    assert again.naming["aligned_to"] == "v-test"
    assert again.alignment is not None and again.alignment.mean_shift < 1e-6
    # copied names that break their guards are reported as missing, never silently accepted
    from prlp.risk.naming import check_names

    assert again.naming["missing"] == check_names(again.centroids["all"], again.names["all"])


def test_cli_risk_outputs_are_checked_before_the_work_and_inputs_by_name(
    tmp_path: Path, features: pd.DataFrame
) -> None:
    """A folder where the clusters file goes, a missing or non-object clusters file, another
    dataset's name: refused naming the file, nothing written."""
    fpath = tmp_path / "f.features.parquet"
    write_parquet(features.iloc[:200], fpath)
    (tmp_path / "cdir").mkdir()
    proc = _prlp("risk", "cluster", fpath, "-o", tmp_path / "cdir", cwd=tmp_path)
    _one_error_line(proc, "cdir", "is a directory")
    assert not (tmp_path / "cdir.labels.parquet").exists()  # refused before the clustering

    labels = features.iloc[:200][["track_id", "frame"]].assign(level="Dangerous", level_ttc="x")
    write_parquet(labels, tmp_path / "c.labels.parquet")
    proc = _prlp("risk", "train", fpath, "--clusters", tmp_path / "c.json", "-o", tmp_path / "m",
                 cwd=tmp_path)  # fmt: skip
    _one_error_line(proc, "c.json", "no such file")  # its mirror flag is not silently dropped
    (tmp_path / "c.json").write_text("[]")
    proc = _prlp("risk", "train", fpath, "--clusters", tmp_path / "c.json", "-o", tmp_path / "m",
                 cwd=tmp_path)  # fmt: skip
    _one_error_line(proc, "c.json", "expected a JSON object, found list")
    assert not (tmp_path / "m").exists()

    name = str(features["dataset"].iloc[0])
    proc = _prlp("risk", "cluster", fpath, "-d", "vci-dut", "-o", tmp_path / "o.json",
                 cwd=tmp_path)  # fmt: skip
    _one_error_line(proc, "f.features.parquet", f"no rows of dataset 'vci-dut' (found ['{name}'])")
    (tmp_path / "m.json").write_bytes(b"\x90\x00binary")
    proc = _prlp("risk", "cluster", fpath, "-o", tmp_path / "o.json", "--metrics",
                 tmp_path / "m.json", cwd=tmp_path)  # fmt: skip
    _one_error_line(proc, "m.json", "not UTF-8 text")
    assert not (tmp_path / "o.json").exists()
