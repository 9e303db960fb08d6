"""``prlp predict``: a tracks or features table + a saved predictor → risk table + figures."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from prlp import LEVELS
from prlp.schema import TRACKS, probability_column

PRLP = [sys.executable, "-m", "prlp.cli"]


@pytest.fixture(scope="module")
def saved(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, pd.DataFrame]:
    from test_registry_support import make_predictor

    root = tmp_path_factory.mktemp("predict")
    predictor, features = make_predictor(lstm=False)
    return predictor.save(root / "predictor"), features


def features_file(
    features: pd.DataFrame, path: Path, before: int | None = None, **settings
) -> Path:
    """A features table as ``prlp features`` writes it (settings and selection recorded).

    ``before``: rows before the whole-track selection (default: as many as kept, nothing
    dropped, which is what serving accepts).
    """
    import json

    from prlp.config import FeatureParams
    from prlp.features.settings import SELECTION_KEY, settings_metadata
    from prlp.io import write_parquet

    rows = len(features)
    selection = {"rows": rows, "rows_before_selection": rows if before is None else before}
    metadata = settings_metadata(FeatureParams(**settings)) | {SELECTION_KEY: json.dumps(selection)}
    return write_parquet(features, path, metadata=metadata)


def _run_predict(table: Path, model: Path, out: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [*PRLP, "predict", str(table), "--model", str(model), "-o", str(out)],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip


def test_a_features_table_built_another_way_is_refused(saved, tmp_path: Path) -> None:
    directory, features = saved
    bare = tmp_path / "bare.parquet"
    features.to_parquet(bare)  # not written by prlp features: its settings are unknown
    other = features_file(features, tmp_path / "other.parquet", causal_window_s=0.2)
    chosen = features_file(features, tmp_path / "chosen.parquet", before=len(features) + 40)
    for table, why in (
        (bare, "records no feature settings"),
        (other, "causal_window_s 0.2"),
        (chosen, f"kept by the whole-track selection (min_track_frames, the interaction rule) "
                 f"(it kept {len(features)} of {len(features) + 40} states)"),
    ):  # fmt: skip
        done = _run_predict(table, directory, tmp_path / "r.parquet")
        assert done.returncode == 1 and why in done.stderr and str(table) in done.stderr
        assert not (tmp_path / "r.parquet").exists()


def test_nothing_to_predict_is_said_and_written_with_the_risk_types(saved, tmp_path) -> None:
    import pyarrow.parquet as pq

    directory, features = saved
    short = features_file(features.groupby("track_id").head(2), tmp_path / "short.parquet")
    done = _run_predict(short, directory, tmp_path / "r.parquet")
    assert done.returncode == 0 and "nothing to predict" in done.stderr, done.stderr
    import pyarrow as pa

    schema = pq.read_schema(tmp_path / "r.parquet")  # typed columns, not null-typed ones
    track_id, k = schema.field("track_id").type, schema.field("k").type
    assert (
        pa.types.is_string(track_id) or pa.types.is_large_string(track_id)
    ) and pa.types.is_integer(k)


def test_predict_tracks_table_gives_risk_sequences_and_timelines(saved, tmp_path: Path) -> None:
    directory, features = saved
    tracks = tmp_path / "tracks.parquet"
    features[TRACKS.names].to_parquet(tracks)
    out, figures = tmp_path / "risk.parquet", tmp_path / "figures"
    done = subprocess.run(
        [
            *PRLP,
            "predict",
            str(tracks),
            "--model",
            str(directory),
            "-o",
            str(out),
            "--figures",
            str(figures),
            "--max-figures",
            "2",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    risk = pd.read_parquet(out)
    assert set(risk["k"]) == {1, 2, 3}
    assert set(risk["level"]) <= set(LEVELS)
    probabilities = risk[[probability_column(level) for level in LEVELS]].sum(axis=1)
    assert probabilities.between(0.99, 1.01).all()
    assert risk["track_id"].nunique() == features["track_id"].nunique()
    assert len(list(figures.glob("timeline_*.png"))) == 2


def test_predict_features_table_is_used_as_is(saved, tmp_path: Path) -> None:
    directory, features = saved
    table = tmp_path / "features.parquet"
    features_file(features, table)
    out = tmp_path / "risk.parquet"
    done = subprocess.run(
        [*PRLP, "predict", str(table), "--model", str(directory), "-o", str(out)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    risk = pd.read_parquet(out)
    per_track = features.groupby("track_id").size()
    # every state with at least min_obs (4) history gets t_pred rows
    assert len(risk) == int(((per_track - 3).clip(lower=0) * 3).sum())


def test_predict_bad_model_is_one_clear_line(tmp_path: Path) -> None:
    table = tmp_path / "t.parquet"
    pd.DataFrame({"x": [1.0]}).to_parquet(table)
    done = subprocess.run(
        [*PRLP, "predict", str(table), "--model", str(tmp_path / "nope")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 1
    assert done.stderr.strip().count("\n") == 0
    assert "neither an MLflow model URI nor a saved predictor folder" in done.stderr


# --- safe loading (issue 17): only promoted versions, never a pickle, never foreign code ------


class Payload:
    """Unpickling this runs ``os.system``: it writes a marker file."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        import os

        return (os.system, (f"touch {self.marker}",))


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory, saved):
    """A sqlite MLflow store with a promoted ``prlp-risk`` version and a rejected one."""
    from test_registry_support import REPO, risk_metrics, write_metrics_dir

    from prlp.config import MlflowParams, Params
    from prlp.registry.register import register_and_gate
    from prlp.registry.tracking import log_retrain

    root = tmp_path_factory.mktemp("store")
    uri = f"sqlite:///{root / 'mlflow.db'}"
    mp = pytest.MonkeyPatch()
    mp.setenv("PRLP_HOME", str(root / "home"))
    mp.delenv("MLFLOW_TRACKING_URI", raising=False)
    params = Params(mlflow=MlflowParams(tracking_uri=uri, retries=0))
    directory, _ = saved
    versions = {}
    try:
        for label, numbers in (("good", (0.01, 0.05, 0.95)), ("bad", (0.30, 0.05, 0.95))):
            metrics = write_metrics_dir(root / label, risk_metrics(*numbers))
            run = log_retrain(params, metrics, repo=REPO)
            decision = register_and_gate(run.run_id, directory, metrics, params)
            versions[label] = (str(decision.version), decision.promote)
    finally:
        mp.undo()
    assert versions["good"][1] and not versions["bad"][1], versions
    return uri, root, versions


def _predict(uri: str, model: str, table: Path, out: Path, home: Path):
    import os

    env = {**os.environ, "MLFLOW_TRACKING_URI": uri, "PRLP_HOME": str(home)}
    return subprocess.run(
        [*PRLP, "predict", str(table), "--model", model, "-o", str(out)],
        capture_output=True, text=True, timeout=300, env=env, cwd=out.parent,
    )  # fmt: skip


def test_predict_loads_the_promoted_champion_from_its_safe_artifacts(saved, store, tmp_path):
    from prlp.predictor import RiskPredictor

    directory, features = saved
    uri, root, versions = store
    table = tmp_path / "features.parquet"
    features_file(features, table)
    for model in ("models:/prlp-risk@champion", f"models:/prlp-risk/{versions['good'][0]}"):
        out = tmp_path / "risk.parquet"
        done = _predict(uri, model, table, out, root / "home")
        assert done.returncode == 0, done.stderr
        got = pd.read_parquet(out)
        expected = RiskPredictor.load(directory).predict(features)
        assert list(got["level"]) == list(expected["level"])
        assert len(got) == len(expected) > 0


def test_predict_refuses_a_version_the_gate_did_not_promote(saved, store, tmp_path):
    _, features = saved
    uri, root, versions = store
    table = tmp_path / "features.parquet"
    features_file(features, table)
    rejected = versions["bad"][0]
    done = _predict(uri, f"models:/prlp-risk/{rejected}", table, tmp_path / "r.parquet", root)
    assert done.returncode == 1, done.stdout + done.stderr
    assert f"version {rejected} was not promoted by the gate" in done.stderr
    assert "prlp.gate.decision='rejected'" in done.stderr
    assert done.stderr.strip().count("\n") == 0 and "Traceback" not in done.stderr
    assert not (tmp_path / "r.parquet").exists()
    for model in (f"runs:/{'0' * 32}/model", "models:/prlp-trajectory@champion"):
        done = _predict(uri, model, table, tmp_path / "r.parquet", root)
        assert done.returncode == 1 and "prlp: error:" in done.stderr, done.stderr


def _register_forged_champion(uri: str, model_dir: Path) -> str:
    """Register a model folder as prlp-risk, tagged as if the gate had promoted it."""
    from mlflow import MlflowClient

    client = MlflowClient(tracking_uri=uri, registry_uri=uri)
    mv = client.create_model_version(
        "prlp-risk",
        source=str(model_dir),
        tags={"prlp.status": "registered", "prlp.gate.decision": "promoted"},
    )
    client.set_registered_model_alias("prlp-risk", "champion", mv.version)
    return str(mv.version)


def test_predict_never_unpickles_a_pyfunc_even_a_forged_champion(saved, store, tmp_path):
    """A python_model.pkl with a payload, registered and aliased champion, is refused unrun."""
    import mlflow.pyfunc

    class Evil(mlflow.pyfunc.PythonModel):
        def __init__(self, marker: Path) -> None:
            self.payload = Payload(marker)

        def predict(self, context, model_input, params=None):
            return model_input

    _, features = saved
    uri, root, _ = store
    marker = tmp_path / "pwned"
    model_dir = tmp_path / "evil-model"
    mlflow.pyfunc.save_model(str(model_dir), python_model=Evil(marker), pip_requirements=[])
    assert not marker.exists()
    table = tmp_path / "features.parquet"
    features_file(features, table)
    version = _register_forged_champion(uri, model_dir)
    from mlflow import MlflowClient

    client = MlflowClient(tracking_uri=uri, registry_uri=uri)
    gated = client.get_registered_model("prlp-risk").tags.get("prlp.gate.champion")
    try:
        # the alias was moved outside the gate: refused before anything is downloaded
        done = _predict(uri, "models:/prlp-risk@champion", table, tmp_path / "r.parquet", root)
        assert done.returncode == 1, done.stdout + done.stderr
        assert f"points at version {version} but the gate last made version" in done.stderr
        # a forger who also rewrites the gate's record still gets no pickle run
        client.set_registered_model_tag("prlp-risk", "prlp.gate.champion", version)
        for model in ("models:/prlp-risk@champion", str(model_dir)):
            done = _predict(uri, model, table, tmp_path / "r.parquet", root)
            assert done.returncode == 1, done.stdout + done.stderr
            assert "is a pickle (cloudpickle): refusing to unpickle it" in done.stderr
            assert not marker.exists(), "the pickle payload ran"
    finally:
        client.delete_model_version("prlp-risk", version)
        client.set_registered_model_tag("prlp-risk", "prlp.gate.champion", str(gated))
        good = max(
            (v for v in client.search_model_versions("name='prlp-risk'")
             if v.tags.get("prlp.gate.decision") == "promoted"),
            key=lambda v: int(v.version),
        )  # fmt: skip
        client.set_registered_model_alias("prlp-risk", "champion", good.version)


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda f: f.update(loader_module="evil.loader"), "foreign loader_module 'evil.loader'"),
        (lambda f: f.update(model_code_path="/x/evil.py"), "is not the prlp-risk entry"),
        (lambda f: f.update(config={"predictor_class": "os:system"}), "is not allowed"),
        (lambda f: f["artifacts"]["predictor"].update(path="../.."), "not a folder inside"),
    ],
)
def test_a_pyfunc_with_a_foreign_loader_or_layout_is_refused(saved, tmp_path, edit, message):
    import yaml

    from prlp.errors import UnsafeModelError
    from prlp.registry.model_files import ModelParts, save_risk_model
    from prlp.registry.serving import load_risk_model

    directory, _ = saved
    model = tmp_path / "model"
    save_risk_model(ModelParts.from_predictor_dir(directory), model)
    assert load_risk_model(model).t_pred == 3  # the genuine model folder loads
    spec = yaml.safe_load((model / "MLmodel").read_text())
    edit(spec["flavors"]["python_function"])
    (model / "MLmodel").write_text(yaml.safe_dump(spec))
    with pytest.raises(UnsafeModelError, match=message):
        load_risk_model(model)


def test_predict_builds_inputs_with_the_models_feature_settings(saved, tmp_path: Path) -> None:
    """The folder's params.yaml (another rate, another causal window) changes nothing."""
    directory, features = saved
    tracks = tmp_path / "tracks.parquet"
    features[TRACKS.names].to_parquet(tracks)
    here, other = tmp_path / "here", tmp_path / "other"
    here.mkdir()
    other.mkdir()
    (other / "params.yaml").write_text("features:\n  fps: 10.0\n  causal_window_s: 0.3\n")
    outs = []
    for cwd in (here, other):
        out = cwd / "risk.parquet"
        done = subprocess.run(
            [*PRLP, "predict", str(tracks), "--model", str(directory), "-o", str(out)],
            capture_output=True, text=True, timeout=300, cwd=cwd,
        )  # fmt: skip
        assert done.returncode == 0, done.stderr
        outs.append(pd.read_parquet(out))
    pd.testing.assert_frame_equal(outs[0], outs[1])


def test_served_rows_never_depend_on_what_a_track_does_later(saved, tmp_path: Path) -> None:
    """Cut every track at T (and add a gap after T to one): the rows up to T are unchanged."""
    from prlp.config import Params
    from prlp.predict import input_features
    from prlp.predictor import RiskPredictor

    directory, features = saved
    predictor = RiskPredictor.load(directory)
    tracks = features[TRACKS.names].copy()
    cut = float(tracks["t"].quantile(0.3))
    longest = tracks.groupby("track_id").size().idxmax()
    later = tracks.assign(t=np.where((tracks["track_id"] == longest) & (tracks["t"] > cut + 0.5),
                                     tracks["t"] + 5.0, tracks["t"]))  # fmt: skip
    served = []
    for i, table in enumerate((later, tracks[tracks["t"] <= cut])):
        path = tmp_path / f"tracks{i}.parquet"
        table.to_parquet(path)
        built, _ = input_features(path, Params(), features=predictor.features)
        risk = predictor.predict(built)
        served.append(risk[risk["t"] <= cut].reset_index(drop=True))
    assert len(served[1]) > 0
    pd.testing.assert_frame_equal(served[0], served[1])


def test_a_model_reading_ego_motion_is_warned_when_the_input_lacks_it(saved) -> None:
    from types import SimpleNamespace

    from prlp.predict import missing_inputs_warning

    _, features = saved
    reads_ego = SimpleNamespace(trajectory=SimpleNamespace(input_columns=("x", "y", "ego_speed")))
    with_ego = features.assign(ego_speed=1.0)
    assert missing_inputs_warning(reads_ego, with_ego) is None
    without = with_ego.assign(ego_speed=np.where(np.arange(len(features)) < 7, np.nan, 1.0))
    assert missing_inputs_warning(reads_ego, without).startswith(f"7 of {len(features)} rows")
    positions_only = SimpleNamespace(trajectory=SimpleNamespace(input_columns=("x", "y")))
    assert missing_inputs_warning(positions_only, without) is None


def test_a_bag_is_read_with_the_sensors_file_beside_it_as_the_ingest_reads_it(tmp_path) -> None:
    from prlp.bags.sensors import sensors_beside
    from prlp.sim.drive import write_drive

    bag = write_drive(tmp_path / "drive.mcap", "crossing", "mcap", seed=1, duration_s=1.0)
    configured = tmp_path / "configured.yaml"
    assert sensors_beside([bag], str(configured)) is None  # topics then found by type
    configured.write_text("{}")
    assert sensors_beside([bag], str(configured)) == configured
    (tmp_path / "sensors.yaml").write_text("{}")
    assert sensors_beside([bag], str(configured)) == tmp_path / "sensors.yaml"


def test_bags_of_folders_with_different_sensors_files_are_refused(tmp_path) -> None:
    """One sensors file is read for all the bags of a run: it must be right for every one."""
    from prlp.bags.sensors import sensors_beside
    from prlp.errors import ConfigError

    rigs = [tmp_path / "a", tmp_path / "b", tmp_path / "c"]
    for rig in rigs:
        rig.mkdir()
    (rigs[0] / "sensors.yaml").write_text("base_frame: base_link\n")
    (rigs[1] / "sensors.yaml").write_text("base_frame: base_link\n")
    same = sensors_beside([rigs[0] / "1.bag", rigs[1] / "2.bag"], "absent.yaml")
    assert same == (rigs[0] / "sensors.yaml").absolute()  # identical bytes: either is right
    (rigs[1] / "sensors.yaml").write_text("base_frame: chassis\n")
    with pytest.raises(ConfigError, match="differs from"):
        sensors_beside([rigs[0] / "1.bag", rigs[1] / "2.bag"], "absent.yaml")
    with pytest.raises(ConfigError, match=r"c has no sensors.yaml"):
        sensors_beside([rigs[0] / "1.bag", rigs[2] / "3.bag"], "absent.yaml")


def test_a_bag_is_perceived_with_the_models_perception_settings_not_the_folders(
    tmp_path,
) -> None:
    """The same model and bag give the same input whatever the serving folder's ingest says."""
    from test_registry_support import make_predictor

    from prlp.config import IngestParams, Params
    from prlp.predict import input_features
    from prlp.predictor import RiskPredictor
    from prlp.sim.drive import write_drive

    bag = write_drive(tmp_path / "drive.mcap", "crossing", "mcap", seed=2, duration_s=6.0)
    trained = IngestParams()
    made, _ = make_predictor(lstm=False)
    made.ingest = trained
    predictor = RiskPredictor.load(made.save(tmp_path / "predictor"))
    assert predictor.ingest == trained  # recorded in predictor.json
    local = Params(ingest={"max_range_m": 8.0, "tracker": {"min_hits": 6, "gate_m": 0.4}})
    served, _ = input_features(bag, local, features=predictor.features, ingest=predictor.ingest)
    reference, _ = input_features(bag, Params(), features=predictor.features)
    assert len(served) > 0
    pd.testing.assert_frame_equal(served, reference)
    folder_settings, _ = input_features(bag, local, features=predictor.features)
    assert len(folder_settings) != len(served)  # what the folder's settings would have served
