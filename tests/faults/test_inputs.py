"""Small input faults found by an outside tester (issue 17, "lesser"): each one a probe.

- ``epochs: true`` was read as ``epochs: 1``; a duplicate YAML key silently kept the last value.
- Atomic outputs were mode 0600 whatever the umask (``tempfile.mkstemp``).
- ``prlp synth`` left its temporary name inside ROS 2 bags (the storage file and metadata.yaml).
- A KITTI label file cut inside a non-pedestrian line was accepted.
"""

from __future__ import annotations

import os
import stat
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest
import yaml

from prlp.config import load_params
from prlp.datasets.kitti import read_labels
from prlp.errors import ConfigError, InputError
from prlp.io import write_json, write_parquet

KITTI_LINE = "0 {tid} {kind} 0 0 -1.7 100.0 150.0 130.0 250.0 1.8 0.6 0.9 1.5 1.6 12.0 -1.6"


@pytest.mark.parametrize("key", ["trajectory.epochs", "trajectory.learning_rate", "seed"])
def test_boolean_is_not_a_number_in_params(tmp_path: Path, key: str) -> None:
    section, _, leaf = key.rpartition(".")
    doc = {section: {leaf: True}} if section else {leaf: True}
    path = tmp_path / "params.yaml"
    path.write_text(yaml.safe_dump(doc))
    with pytest.raises(ConfigError, match=rf"{path}: key '{key}': expects a number, not a boolean"):
        load_params(path)


def test_duplicate_yaml_key_names_the_key_and_line(tmp_path: Path) -> None:
    path = tmp_path / "params.yaml"
    path.write_text("trajectory:\n  epochs: 20\n  batch_size: 8\n  epochs: 2\n")
    with pytest.raises(ConfigError, match=r"line 4: duplicate key 'epochs'") as info:
        load_params(path)
    assert str(path) in str(info.value) and "\n" not in str(info.value)


def test_numbers_and_strings_still_load(tmp_path: Path) -> None:
    path = tmp_path / "params.yaml"
    path.write_text("trajectory:\n  epochs: 3\n  learning_rate: 1\n")
    params = load_params(path)
    assert params.trajectory.epochs == 3 and params.trajectory.learning_rate == 1.0


@pytest.mark.parametrize("mask", [0o022, 0o002, 0o077])
def test_atomic_outputs_follow_the_umask(tmp_path: Path, mask: int) -> None:
    code = (
        "import os, sys\n"
        f"os.umask({mask})\n"
        "from prlp.io import write_json\n"
        "write_json({'a': 1}, sys.argv[1])\n"
    )
    target = tmp_path / f"out-{mask:o}.json"
    subprocess.run([sys.executable, "-c", code, str(target)], check=True)
    assert stat.S_IMODE(target.stat().st_mode) == 0o666 & ~mask


def test_atomic_outputs_in_this_process_are_not_private(tmp_path: Path) -> None:
    mask = os.umask(0o022)
    os.umask(mask)
    json_path = write_json({"a": 1}, tmp_path / "a.json")
    parquet_path = write_parquet(pd.DataFrame({"a": [1]}), tmp_path / "a.parquet")
    for path in (json_path, parquet_path):
        assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~mask, path


@pytest.mark.parametrize("fmt", ["mcap", "sqlite3"])
def test_synth_ros2_bags_carry_no_temporary_name(tmp_path: Path, fmt: str) -> None:
    from prlp.sim.drive import DriveOptions, write_drive

    out = write_drive(
        tmp_path / f"drive.{fmt}", "crossing", fmt, 3, 1.0, options=DriveOptions(image="none")
    )
    names = [p.name for p in out.iterdir()]
    metadata = (out / "metadata.yaml").read_text()
    assert ".tmp" not in metadata and not any(".tmp" in n for n in names), (names, metadata)
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")], "staging left behind"


def test_kitti_label_cut_inside_a_non_pedestrian_line_is_refused(tmp_path: Path) -> None:
    full = [
        KITTI_LINE.format(tid=1, kind="Pedestrian"),
        KITTI_LINE.format(tid=2, kind="Car"),
    ]
    good = tmp_path / "good.txt"
    good.write_text("\n".join(full) + "\n")
    assert len(read_labels(good)) == 1
    cut = tmp_path / "0000.txt"
    cut.write_text(full[0] + "\n" + full[1][: len(full[1]) // 2] + "\n")
    with pytest.raises(InputError, match=r"0000\.txt.*line\(s\) 2: fewer than 17 fields"):
        read_labels(cut)
