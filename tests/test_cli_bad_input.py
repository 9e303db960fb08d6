"""The real CLI (subprocess) on bad input: one clear line naming the file, no output left behind."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from prlp.config import load_params
from prlp.errors import ConfigError, InputError
from prlp.io import atomic_path, write_parquet

PRLP = Path(sys.executable).with_name("prlp")


def run(*args: str | Path, cwd: Path) -> subprocess.CompletedProcess[str]:
    """Run ``prlp`` in ``cwd`` (no params.yaml there: built-in defaults apply)."""
    return subprocess.run(
        [str(PRLP), *map(str, args)], capture_output=True, text=True, cwd=cwd, timeout=300
    )


def one_error_line(proc: subprocess.CompletedProcess[str]) -> str:
    assert proc.returncode == 1, proc.stdout + proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("prlp: error: "), proc.stderr
    return lines[0]


def test_infinite_or_binary_params_are_config_errors(tmp_path: Path) -> None:
    inf = tmp_path / "inf.yaml"
    inf.write_text("features:\n  fps: .inf\n")
    with pytest.raises(ConfigError, match=r"inf\.yaml.*features\.fps"):
        load_params(inf)
    binary = tmp_path / "bin.yaml"
    binary.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(ConfigError, match=r"bin\.yaml: not a text \(UTF-8\) params file"):
        load_params(binary)


def test_an_output_onto_a_folder_or_under_a_file_is_refused(tmp_path: Path) -> None:
    folder = tmp_path / "out"
    folder.mkdir()
    with pytest.raises(InputError, match="is a directory, not an output file"):
        write_parquet(pd.DataFrame({"a": [1]}), folder)
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(InputError, match="is a file, not a folder"), atomic_path(blocker / "x.p"):
        pass
    assert blocker.read_text() == "x" and [p.name for p in folder.iterdir()] == []


def test_train_classifier_refuses_a_folder_without_labelled_frames(tmp_path: Path) -> None:
    empty = tmp_path / "empty"
    empty.mkdir()
    out = tmp_path / "model.json"
    line = one_error_line(run("perception", "train-classifier", empty, "-o", out, cwd=tmp_path))
    assert "empty: no labelled KITTI object frame found" in line
    assert not out.exists()


def test_trajectory_train_refuses_a_horizon_below_one(tmp_path: Path) -> None:
    done = run("trajectory", "train", tmp_path / "f.parquet", "--t-pred", "0", cwd=tmp_path)
    assert done.returncode == 2 and "--t-pred" in done.stderr


def test_perception_evaluate_names_a_table_without_its_columns(tmp_path: Path) -> None:
    tracks = tmp_path / "tracks.parquet"
    truth = tmp_path / "truth.parquet"
    table = pd.DataFrame({"frame": [0], "track_id": ["a"], "x": [1.0], "y": [np.float64(0)]})
    write_parquet(table.drop(columns="frame"), tracks)
    write_parquet(table, truth)
    line = one_error_line(
        run("perception", "evaluate", "--tracks", tracks, "--truth", truth, cwd=tmp_path)
    )
    assert "tracks.parquet: missing column(s) frame" in line
    text = tmp_path / "text.parquet"
    text.write_text("not parquet")
    write_parquet(table, tracks)
    line = one_error_line(
        run("perception", "evaluate", "--tracks", tracks, "--truth", text, cwd=tmp_path)
    )
    assert "text.parquet: not a readable Parquet file" in line


def test_predict_refuses_a_figures_path_that_is_a_file_before_writing(tmp_path: Path) -> None:
    figures = tmp_path / "figures"
    figures.write_text("x")
    out = tmp_path / "risk.parquet"
    args = ("predict", tmp_path / "f.parquet", "-m", tmp_path, "-o", out, "--figures", figures)
    line = one_error_line(run(*args, cwd=tmp_path))
    assert "figures: is a file, not a folder for the figures" in line
    assert not out.exists()


def test_a_write_that_fails_names_its_file_and_keeps_the_old_one(tmp_path: Path) -> None:
    """A full disk (a file-size limit here): the error names the output, the old file stays."""
    target = tmp_path / "model.json"
    target.write_text('{"old": true}\n')
    code = (
        "import resource, sys\n"
        "from prlp.io import write_json\n"
        "resource.setrlimit(resource.RLIMIT_FSIZE, (1024, 1024))\n"
        "write_json({'x': 'y' * 5000}, sys.argv[1])\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code, str(target)], capture_output=True, text=True, timeout=60
    )
    assert proc.returncode != 0
    assert f"File too large, writing: '{target}'" in proc.stderr
    assert target.read_text() == '{"old": true}\n'
    assert [p.name for p in tmp_path.iterdir()] == ["model.json"]  # no temporary left


def test_a_predictor_folder_holds_only_what_was_last_saved(tmp_path: Path) -> None:
    """Re-saving into a folder leaves no stale file; a failed save keeps the earlier folder."""
    from prlp.io import atomic_dir
    from prlp.registry.model_files import ModelParts

    folder = tmp_path / "predictor"
    with atomic_dir(folder, "predictor.json") as tmp:
        (tmp / "trajectory.pt").write_text("an earlier LSTM")
        (tmp / "predictor.json").write_text('{"trajectory": "lstm"}')
    with atomic_dir(folder, "predictor.json") as tmp:
        (tmp / "predictor.json").write_text('{"trajectory": "cv"}')
    assert sorted(p.name for p in folder.iterdir()) == ["predictor.json"]
    with pytest.raises(RuntimeError), atomic_dir(folder, "predictor.json") as tmp:
        (tmp / "predictor.json").write_text("half")
        raise RuntimeError("crash mid-save")
    assert (folder / "predictor.json").read_text() == '{"trajectory": "cv"}'
    assert sorted(p.name for p in tmp_path.iterdir()) == ["predictor"]
    link = tmp_path / "served"
    link.symlink_to(folder)
    with atomic_dir(
        link, "predictor.json"
    ) as tmp:  # the folder the link names is replaced, the link stays
        (tmp / "predictor.json").write_text('{"trajectory": "cv", "v": 2}')
    assert link.is_symlink() and (folder / "predictor.json").read_text().endswith('"v": 2}')
    assert sorted(p.name for p in tmp_path.iterdir()) == ["predictor", "served"]
    link.unlink()
    # registration takes the trajectory model predictor.json names (tests/test_predictor.py)
    (folder / "predictor.json").write_text('{"trajectory": "lstm"}')
    with pytest.raises(
        InputError, match=r"trajectory\.pt: missing: predictor\.json serves an LSTM"
    ):
        ModelParts.from_predictor_dir(folder)


def test_json_inputs_that_are_not_json_objects_are_named(tmp_path: Path) -> None:
    from prlp.io import read_json, read_json_object, update_json

    binary = tmp_path / "b.json"
    binary.write_bytes(b"\x90\x00")
    with pytest.raises(InputError, match=r"b\.json: not a JSON file \(not UTF-8 text\)"):
        read_json(binary)
    with pytest.raises(InputError, match="is a directory, not a JSON file"):
        read_json(tmp_path)
    listed = tmp_path / "l.json"
    listed.write_text("[1, 2]")
    with pytest.raises(InputError, match=r"l\.json: expected a JSON object, found list"):
        read_json_object(listed)
    with pytest.raises(InputError, match=r"l\.json: expected a JSON object"):
        update_json(listed, "kitti", {})
    assert listed.read_text() == "[1, 2]"


def test_perception_scores_with_nothing_to_count_are_written_as_null(tmp_path: Path) -> None:
    truth = tmp_path / "truth.parquet"
    pd.DataFrame({"frame": [0, 1], "track_id": ["p", "p"], "x": [5.0, 5.1], "y": [0.0, 0.0]}
                 ).to_parquet(truth)  # fmt: skip
    tracks = tmp_path / "tracks.parquet"
    empty = {"frame": int, "track_id": str, "x": float, "y": float}
    pd.DataFrame({k: pd.Series(dtype=v) for k, v in empty.items()}).to_parquet(tracks)
    out = tmp_path / "perception.json"
    proc = run("perception", "evaluate", "--tracks", tracks, "--truth", truth, "-o", out,
               cwd=tmp_path)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    import json

    scores = json.loads(out.read_text())["tracks"]
    assert scores["recall"] == 0.0 and scores["precision"] is None  # no detection: undefined


def test_a_summary_of_no_metrics_is_refused_and_keeps_the_last_one(tmp_path: Path) -> None:
    out = tmp_path / "summary.json"
    out.write_text('{"a": 1}\n')
    (tmp_path / "params.yaml").write_text("{}\n")  # the stage's --params default
    line = one_error_line(run("pipeline", "summary", "kitti", tmp_path / "none", "-o", out,
                              cwd=tmp_path))  # fmt: skip
    assert "no metrics part of dataset 'kitti'" in line
    assert out.read_text() == '{"a": 1}\n'


def test_registry_log_refuses_a_missing_plots_folder_before_a_run(tmp_path: Path) -> None:
    line = one_error_line(run("registry", "log", "--metrics-dir", tmp_path, "--plots-dir",
                              tmp_path / "missing", cwd=tmp_path))  # fmt: skip
    assert "missing: no such folder of figures (--plots-dir)" in line
    assert not (tmp_path / "mlruns").exists() and not list(tmp_path.glob("*.db"))


def test_perception_evaluate_of_a_missing_bag_names_the_bag(tmp_path: Path) -> None:
    line = one_error_line(run("perception", "evaluate", "--bag", tmp_path / "gone.mcap",
                              cwd=tmp_path))  # fmt: skip
    assert f"{tmp_path / 'gone.mcap'}: no such bag" in line


def test_a_folder_replacement_that_fails_rolls_back(tmp_path: Path, monkeypatch) -> None:
    import os

    import prlp.io as io_module

    folder = tmp_path / "predictor"
    folder.mkdir()
    (folder / "predictor.json").write_text("earlier")
    real, calls = os.replace, []

    def second_rename_fails(src, dst):
        calls.append(dst)
        if len(calls) == 2:  # the new folder into place: fails after the old one moved aside
            raise OSError(28, "No space left on device")
        return real(src, dst)

    monkeypatch.setattr(io_module.os, "replace", second_rename_fails)
    with pytest.raises(OSError), io_module.atomic_dir(folder, "predictor.json") as tmp:
        (tmp / "predictor.json").write_text("new")
    monkeypatch.undo()
    assert (folder / "predictor.json").read_text() == "earlier"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["predictor"]


@pytest.mark.parametrize("command", [["ingest", "x.bag"], ["synth", "--duration", "1"]])
def test_an_output_folder_that_is_a_file_is_named(tmp_path: Path, command: list[str]) -> None:
    (tmp_path / "afile").write_text("x")
    line = one_error_line(run(*command, "-o", tmp_path / "afile", cwd=tmp_path))
    assert f"{tmp_path / 'afile'}: is a file, not the" in line
