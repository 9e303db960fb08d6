"""The HTML run report: self-contained, every figure inlined, and it renders in a real browser."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import pytest

from prlp.report.html import build_report

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


def _figure(path: Path, title: str) -> None:
    fig, ax = plt.subplots(figsize=(3, 2))
    ax.plot([1, 2, 3], [0.2, 0.4, 0.7])
    ax.set_title(title)
    fig.savefig(path, dpi=60)
    plt.close(fig)


@pytest.fixture()
def run_outputs(tmp_path: Path) -> tuple[Path, Path]:
    metrics, plots = tmp_path / "metrics", tmp_path / "plots"
    metrics.mkdir()
    (plots / "kitti").mkdir(parents=True)
    (metrics / "trajectory.json").write_text(
        json.dumps(
            {
                "kitti": {
                    "t_pred": 5,
                    "ade": {"lstm": [0.1, 0.2], "cv": [0.1, 0.3]},
                    "fde": {"lstm": [0.1, 0.3], "cv": [0.1, 0.4]},
                }
            }
        )
    )
    (metrics / "risk.json").write_text(
        json.dumps(
            {
                "kitti": {
                    "accuracy": 0.93,
                    "labels": ["Dangerous", "Alert"],
                    "confusion": [[9, 1], [0, 10]],
                    "error": {"Dangerous": 0.1, "Alert": 0.0},
                }
            }
        )
    )
    (metrics / "gate.json").write_text(json.dumps({"promote": False, "reason": "Dangerous 0.1"}))
    for name in ("trajectory_ade", "aic_bic", "confusion_matrix", "mystery"):
        _figure(plots / "kitti" / f"{name}.png", name)
    return metrics, plots


def test_report_is_self_contained(run_outputs: tuple[Path, Path], tmp_path: Path) -> None:
    metrics, plots = run_outputs
    out = build_report(metrics, plots, tmp_path / "report.html", meta={"run": "abc"})
    page = out.read_text()
    assert page.count("data:image/png;base64,") == 4
    assert not re.search(r"(src|href)=['\"]https?://", page), "report must not load from a CDN"
    assert "ADE lstm" in page and "not promoted" in page and "Other figures" in page
    assert "Not produced in this run" in page  # classifier section has no inputs
    assert not list(tmp_path.glob(".report.html.*")), "temporary file left behind"


@pytest.mark.skipif(
    CHROMIUM is None, reason="Debian's chromium is not installed (apt-get install chromium)"
)
def test_report_renders_in_headless_chromium(
    run_outputs: tuple[Path, Path], tmp_path: Path
) -> None:
    metrics, plots = run_outputs
    report = build_report(metrics, plots, tmp_path / "report.html")
    probe = tmp_path / "probe.html"
    probe.write_text(
        report.read_text().replace(
            "</body>",
            "<script>window.addEventListener('load',()=>{const i=[...document.images];"
            "document.body.setAttribute('data-loaded',"
            "i.filter(x=>x.complete&&x.naturalWidth>0).length+'/'+i.length);});</script></body>",
        )
    )
    flags = [
        CHROMIUM,
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        f"--user-data-dir={tmp_path / 'profile'}",
        "--virtual-time-budget=5000",
    ]
    dom = subprocess.run(
        [*flags, "--dump-dom", probe.as_uri()],
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
    ).stdout
    assert 'data-loaded="4/4"' in dom
    shot = tmp_path / "report.png"
    subprocess.run(
        [*flags, f"--screenshot={shot}", "--window-size=1200,2000", report.as_uri()],
        capture_output=True,
        timeout=120,
        check=True,
    )
    assert shot.stat().st_size > 10_000


def _timeline(tmp_path: Path) -> Path:
    """An evaluation timeline table: true level at each 1/6.5 s step, predictions k = 1, 2."""
    import pandas as pd

    true = ["Independently Safe"] * 3 + ["Alert"] * 3 + ["Dangerous"] * 4
    t = [i / 6.5 for i in range(len(true))]
    table = pd.DataFrame({"track_id": "s/ped1", "frame": range(len(t)), "t": t,
                          "x": [10.0 - i for i in range(len(t))], "y": 2.0,
                          "level_true": true})  # fmt: skip
    # k=1 is right everywhere it can be checked; k=2 always says "Independently Safe"
    table["level_1"] = [*true[1:], true[-1]]
    table["level_2"] = "Independently Safe"
    for k in (1, 2):
        table[f"pred_x_{k}"], table[f"pred_y_{k}"] = table["x"] - k, 2.0
    path = tmp_path / "plots" / "risk" / "kitti" / "timeline.csv"
    path.parent.mkdir(parents=True, exist_ok=True)
    table.to_csv(path, index=False)
    return path


def test_timeline_agreement_compares_each_prediction_with_the_truth_it_predicted(
    tmp_path: Path,
) -> None:
    import pandas as pd

    from prlp.report.timeline import plot_true_vs_predicted, timeline_agreement

    table = pd.read_csv(_timeline(tmp_path))
    wrong, total = timeline_agreement(table)
    assert total == 9 + 8  # k=1 checks 9 rows, k=2 checks 8 (the last ones point past the end)
    assert wrong == 7  # k=2 targets rows 2..9: 7 of them are Alert or Dangerous; k=1 is right
    out = plot_true_vs_predicted(table, tmp_path / "fig13.png")
    assert out.stat().st_size > 5_000


def test_report_opens_with_the_safety_reviewers_section(
    run_outputs: tuple[Path, Path], tmp_path: Path
) -> None:
    metrics, plots = run_outputs
    risk = json.loads((metrics / "risk.json").read_text())
    entry = risk["kitti"]
    entry["change_accuracy"] = 0.61
    entry["baselines"] = {
        "cv": {"accuracy": 0.88, "change_accuracy": 0.42, "error": {"Dangerous": 0.2}},
        "persistence": {"accuracy": 0.90, "change_accuracy": 0.0, "error": {"Dangerous": 0.3}},
    }
    entry["change_accuracy_per_horizon"] = {
        "model": {"1": {"value": 0.7, "ci": [0.6, 0.8], "n": 40}},
        "cv": {"1": {"value": 0.5, "ci": [0.4, 0.6], "n": 40}},
    }
    entry["lead_time"] = {"model": {"n_onsets": 12, "warned": 0.75, "mean_frames": 2.5,
                                    "mean_s": 0.38}}  # fmt: skip
    entry["views"] = {"paper": {"accuracy": 0.95, "error": {"Dangerous": 0.05}}}
    entry["now"] = {"accuracy": 0.97, "error": {"Dangerous": 0.0412, "Alert": 0.02}, "n": 9}
    entry["error_per_horizon"] = {"model": {"1": {"Dangerous": 0.0567}, "2": {"Dangerous": 0.08}}}
    entry["protocol"] = {"population": {"kept_share": 0.587, "rule": "kept in hindsight"}}
    (metrics / "risk.json").write_text(json.dumps(risk))
    levels = {
        "Dangerous": {"x": 6.0, "y": 0.5, "vx": -4.0, "vy": 0.0, "ttc": 1.5},
        "Alert": {"x": 18.0, "y": 1.0, "vx": -6.0, "vy": 0.0, "ttc": 3.0},
        "Jointly Safe": {"x": 8.0, "y": 4.0, "vx": -0.5, "vy": 0.2, "ttc": 9.5},
        "Independently Safe": {"x": 20.0, "y": -8.0, "vx": 1.0, "vy": -1.0, "ttc": 10.0},
    }
    naming = {"ok": True, "missing": [], "rule": "r"}
    clustering = {"kitti": {"k": 4, "levels": levels, "naming": naming}}
    (metrics / "clustering.json").write_text(json.dumps(clustering))
    (metrics / "gate.json").write_text(json.dumps({
        "promote": False, "reason": "kitti Dangerous miss rate 0.100 >= 0.050",
        "candidate": {"audit_id": "a1", "datasets": {"kitti": {
            "accuracy": 0.93, "dangerous_error": 0.1, "alert_error": 0.0}}},
        "champion": {"audit_id": "a1", "datasets": {"kitti": {
            "accuracy": 0.94, "dangerous_error": 0.04, "alert_error": 0.01}}},
    }))  # fmt: skip
    _timeline(tmp_path)
    limits = {"max_dangerous_error": 0.05, "max_alert_error": 0.15}
    out = build_report(metrics, plots, tmp_path / "report.html", gate_limits=limits)
    page = out.read_text()
    first = page.index("id='safety'")
    assert first < page.index("id='data'") < page.index("id='gate'")
    safety = page[first : page.index("id='data'")]
    for text in ("persistence", "constant velocity", "0.610", "0.420", "0.880", "0.900",
                 "0.75", "paper", "on a collision course soon and close", "TTC 1.5 s",
                 "challenger", "champion", "Dangerous &lt; 0.05", "[0.600, 0.800]",
                 "0.041", "0.057", "k=0",
                 "Scored population (59% of the states a vehicle predicts): kept in"):  # fmt: skip
        assert text in safety, text
    assert "fig13" in safety and safety.count("data:image/png;base64,") == 1
    assert page.count("data:image/png;base64,") == 5  # the 4 plots + Fig. 13
    # Without limits passed in, the report shows those the gate's recorded checks applied.
    gate = json.loads((metrics / "gate.json").read_text())
    gate["checks"] = [
        {"dataset": "kitti", "name": name, "value": 0.1, "limit": limit, "passed": True}
        for name, limit in (
            ("Dangerous miss rate < threshold", 0.04),
            ("Alert miss rate < threshold", 0.13),
            ("false-warning rate < threshold", 0.12),
        )
    ]
    gate["candidate"]["datasets"]["kitti"]["false_warning"] = 0.0777
    (metrics / "gate.json").write_text(json.dumps(gate))
    page = build_report(metrics, plots, tmp_path / "report2.html").read_text()
    for text in ("Dangerous &lt; 0.04", "Alert &lt; 0.13", "false warnings &lt; 0.12", "0.078"):
        assert text in page, text


def test_tables_name_the_horizons_and_the_classifier_study(tmp_path: Path) -> None:
    metrics, plots = tmp_path / "metrics", tmp_path / "plots"
    metrics.mkdir()
    plots.mkdir()
    ade = {"lstm": [0.1, 0.2, 0.3], "cv": [0.1, 0.25, 0.4]}
    trajectory = {"kitti": {"t_pred": 5, "t_pred_study": [1, 3, 5], "ade": ade}}
    (metrics / "trajectory.json").write_text(json.dumps(trajectory))
    study = {"gaussian": {"accuracy": 0.91, "folds": [0.9, 0.92], "n_support": 120}}
    classifier = {"kitti": {"all": study, "best": {"all": "gaussian"}, "mirror_symmetric": True}}
    (metrics / "classifier.json").write_text(json.dumps(classifier))
    page = build_report(metrics, plots, tmp_path / "report.html").read_text()
    assert "T=5" in page and "T=2" not in page  # the study's horizons, not 1..n
    assert "Φ_all / gaussian" in page and "support vectors" in page  # a table, not a JSON dump
