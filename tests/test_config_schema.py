from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from prlp.config import flatten, load_params
from prlp.errors import ConfigError, SchemaError
from prlp.schema import validate

REPO = Path(__file__).resolve().parent.parent


def _tracks(n: int = 3) -> pd.DataFrame:
    return pd.DataFrame(
        {
            "dataset": ["d"] * n,
            "scene": ["s"] * n,
            "track_id": ["a"] * n,
            "frame": list(range(n)),
            "t": np.arange(n) / 10,
            "x": np.ones(n),
            "y": np.zeros(n),
            "ego_speed": [None] * n,
            "ego_yaw_rate": [None] * n,
            "source": ["test"] * n,
        }
    )


def test_repo_params_file_is_valid() -> None:
    params = load_params(REPO / "params.yaml")
    assert params.features.fps == 6.5
    assert "trajectory.t_pred" in flatten(params)


def test_unknown_key_names_key_and_file(tmp_path: Path) -> None:
    bad = tmp_path / "params.yaml"
    bad.write_text("trajectory:\n  hiden_size: 3\n")
    with pytest.raises(ConfigError, match=r"params.yaml: unknown key 'trajectory.hiden_size'"):
        load_params(bad)


def test_wrong_type_and_range(tmp_path: Path) -> None:
    bad = tmp_path / "p.yaml"
    bad.write_text("risk:\n  clustering:\n    k: 1\ntrajectory:\n  epochs: many\n")
    with pytest.raises(ConfigError) as info:
        load_params(bad)
    assert "risk.clustering.k" in str(info.value)
    assert "trajectory.epochs" in str(info.value)


def test_a_tracks_store_the_pipeline_does_not_read_is_refused(tmp_path: Path) -> None:
    """The bags source reads data/interim: an ingest store elsewhere would never be trained on."""
    from prlp.pipeline.sources import PARTITIONS

    bad = tmp_path / "p.yaml"
    bad.write_text("orchestration:\n  store: data/elsewhere\n")
    with pytest.raises(ConfigError, match="must be data/interim") as info:
        load_params(bad)
    assert "orchestration.store" in str(info.value) and str(bad) in str(info.value)
    good = tmp_path / "g.yaml"
    good.write_text("orchestration:\n  store: data/interim/\n")
    assert PARTITIONS.parent == Path(load_params(good).orchestration.store)


@pytest.mark.parametrize(
    "where",
    [
        "models/kitti/clusters.json",
        "/tmp/levels.json",
        "data/reference/../x.json",
        "data/reference",
    ],
)
def test_a_reference_outside_the_tracked_folder_is_refused(tmp_path: Path, where: str) -> None:
    """The cluster stage depends on data/reference: a reference elsewhere escapes dvc repro."""
    bad = tmp_path / "p.yaml"
    bad.write_text(f"risk:\n  reference: {where}\n")
    with pytest.raises(ConfigError, match="must be a file under data/reference/") as info:
        load_params(bad)
    assert "risk.reference" in str(info.value)
    good = tmp_path / "g.yaml"
    good.write_text("risk:\n  reference: data/reference/{dataset}.json\n")
    assert load_params(good).risk.reference == "data/reference/{dataset}.json"


def test_the_reference_folder_is_a_dependency_of_the_cluster_stage() -> None:
    import yaml

    from prlp.config import REFERENCE_DIR

    stage = yaml.safe_load((REPO / "dvc.yaml").read_text())["stages"]["cluster"]["do"]
    assert REFERENCE_DIR in stage["deps"]
    assert (REPO / REFERENCE_DIR / "README.md").is_file()  # git-tracked, so it always exists


def test_a_boolean_number_names_its_dotted_key(tmp_path: Path) -> None:
    cases = (("trajectory:\n  epochs: true\n", "trajectory.epochs"), ("seed: no\n", "seed"))
    for text, key in cases:
        bad = tmp_path / "b.yaml"
        bad.write_text(text)
        with pytest.raises(ConfigError) as info:
            load_params(bad)
        assert f"key '{key}': expects a number, not a boolean" in str(info.value), info.value


def test_missing_explicit_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="no such params file"):
        load_params(tmp_path / "absent.yaml")


def test_validate_accepts_and_types() -> None:
    out = validate(_tracks(), "tracks")
    assert out["frame"].dtype == np.int64
    assert list(out.columns)[:3] == ["dataset", "scene", "track_id"]


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda df: df.drop(columns=["x"]), "missing column"),
        (lambda df: df.assign(x=[1.0, np.nan, 1.0]), r"column x has 1 missing \(null/NaN\)"),
        (lambda df: df.assign(y=[1.0, np.inf, 1.0]), "column y has 1 NaN/inf"),
        (lambda df: df.assign(frame=[0, 0, 1]), "duplicate key"),
        (lambda df: df.iloc[:0], "empty"),
        (lambda df: df.assign(t=["a", "b", "c"]), "column t cannot be read"),
        (lambda df: df.assign(t=[0.0, 0.2, 0.1]), r"time runs backwards in track a .*frame 2"),
    ],
)
def test_validate_rejects(mutate, message: str) -> None:
    with pytest.raises(SchemaError, match=message):
        validate(mutate(_tracks()), "tracks", source="x.parquet")


def test_cli_help_is_fast_and_lazy() -> None:
    code = (
        "import sys, prlp.cli; "
        "mods = ('torch', 'mlflow', 'prefect', 'sklearn', 'dvc'); "
        "heavy = [m for m in mods if m in sys.modules]; "
        "print(','.join(heavy))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "", f"heavy modules imported by the CLI: {out.stdout}"
