"""The report's perception section renders what ``prlp perception evaluate`` writes."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pandas as pd

from prlp.perception.evaluate import evaluate_tracks, summarise
from prlp.report.html import build_report
from prlp.report.perception import METRICS_FILE, perception_html


def _kitti_doc() -> dict:
    """The ``--kitti`` layout, pooled by the evaluation's own :func:`summarise`."""
    lidar = [
        {"name": "a", "gt": 8, "tp": 8, "fp": 1, "fn": 0, "sq_err": 0.08},
        {"name": "b", "gt": 2, "tp": 1, "fp": 3, "fn": 1, "sq_err": 0.01},
    ]
    fusion = [
        {"name": "a", "gt": 8, "tp": 6, "fp": 0, "fn": 2, "sq_err": 0.06},
        {"name": "b", "gt": 2, "tp": 1, "fp": 1, "fn": 1, "sq_err": 0.01},
    ]
    return {
        "held_out": True,
        "max_range_m": 25.0,
        "lidar": {"pooled": summarise(lidar), "frames": lidar},
        "fusion": {"pooled": summarise(fusion), "frames": fusion},
    }


def _tracks_doc() -> dict:
    """The ``--tracks`` layout from a real scoring: one ID switch (track a -> c)."""
    truth = pd.DataFrame({"frame": [0, 1, 2], "track_id": "p", "x": 5.0, "y": 0.0})
    pred = pd.DataFrame({"frame": [0, 1, 2], "track_id": ["a", "a", "c"], "x": 5.1, "y": 0.0})
    return {"tracks": evaluate_tracks(pred, truth)}


def _section(page: str) -> str:
    match = re.search(r"<h2 id='perception'>(.*?)(<h2 |</body>)", page, re.S)
    assert match, "no perception section"
    return match.group(1)


def test_kitti_figures_per_source_are_in_the_report(tmp_path: Path) -> None:
    metrics = tmp_path / "metrics"
    metrics.mkdir()
    (metrics / METRICS_FILE).write_text(json.dumps(_kitti_doc()))
    page = build_report(metrics, tmp_path / "plots", tmp_path / "r.html").read_text()
    sec = _section(page)
    # LiDAR: 9 of 10 found, 4 false -> recall 0.900, precision 9/13 = 0.692.
    assert re.search(r"<td class=k>lidar</td><td>10</td><td>9</td><td>4</td>", sec)
    assert "0.900" in sec and "0.692" in sec
    # Fusion: 7 of 10, 1 false -> recall 0.700, precision 0.875; RMSE sqrt(0.07/7) = 0.100.
    assert "0.700" in sec and "0.875" in sec and "0.100" in sec
    assert "within 25 m" in sec and "held-out" in sec
    assert sec.count("per frame") == 2


def test_tracks_figures_show_identity_switches(tmp_path: Path) -> None:
    html = perception_html({"drive": _tracks_doc()})
    assert "<h3>drive</h3>" in html and "ID switches" in html
    assert re.search(r"<td class=k>tracks</td><td>3</td><td>3</td><td>0</td><td>0</td>", html)
    row = re.search(r"<td class=k>tracks</td>(.*?)</tr>", html)
    assert row is not None and "<td>1</td>" in row.group(1)  # the one identity switch


def test_without_an_evaluation_file_the_section_says_so(tmp_path: Path) -> None:
    metrics = tmp_path / "metrics"
    metrics.mkdir()
    page = build_report(metrics, tmp_path / "plots", tmp_path / "r.html").read_text()
    assert "Not produced in this run" in _section(page)
    assert "No perception figures" in perception_html({"other": 1})
