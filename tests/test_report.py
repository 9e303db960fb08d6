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
