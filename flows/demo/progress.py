"""Progress of the demo: one rich line per stage (spinner, then its wall time).

:class:`StageBoard` draws the lines; :class:`Follower` ticks the nightly flow's stages as the
files marking their ends appear (or are rewritten: a marker counts once it is newer than the
night's start, so the second night's lines do not tick on the first night's outputs);
:func:`pipeline_stages` lists those stages and files.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = ["Follower", "StageBoard", "pipeline_stages"]


class StageBoard:
    """One rich progress line per stage: a spinner while it runs, its wall time when done."""

    def __init__(self, console: Any) -> None:
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            SpinnerColumn,
            TextColumn,
            TimeElapsedColumn,
        )

        self.progress = Progress(
            SpinnerColumn(),
            TextColumn("{task.description}"),
            BarColumn(bar_width=10),
            MofNCompleteColumn(),
            TimeElapsedColumn(),
            TextColumn("[dim]{task.fields[note]}"),
            console=console,
        )
        self.times: dict[str, float] = {}
        self._tasks: dict[str, Any] = {}
        self._started: dict[str, float] = {}
        self._lock = threading.Lock()

    def __enter__(self) -> StageBoard:
        self.progress.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.progress.stop()

    def start(self, name: str, total: int = 1) -> None:
        """Open a stage line (its clock starts now)."""
        with self._lock:
            self._started[name] = time.perf_counter()
            self._tasks[name] = self.progress.add_task(name, total=total, note="")

    def advance(self, name: str, note: str = "") -> None:
        """One more unit of a multi-unit stage is done."""
        self.progress.update(self._tasks[name], advance=1, note=note)

    def done(self, name: str, note: str = "") -> None:
        """Close a stage line: it leaves the live display as a permanent line with its time."""
        if name not in self._tasks:
            self.start(name)
        with self._lock:
            if name in self.times:
                return
            self.times[name] = time.perf_counter() - self._started[name]
            self.progress.remove_task(self._tasks[name])
            self.progress.console.print(
                f"[green]✓[/] {name:<46} {self.times[name]:6.1f} s  [dim]{note}[/]",
                highlight=False,
            )

    def fail(self, name: str, note: str) -> None:
        """Close a stage line as failed."""
        if name not in self._tasks:
            self.start(name)
        with self._lock:
            self.progress.remove_task(self._tasks[name])
            elapsed = time.perf_counter() - self._started[name]
            self.progress.console.print(
                f"[red]✗ {name:<46} {elapsed:6.1f} s  {note}[/]",
                highlight=False,
            )


class Follower:
    """Ticks a sequence of stage lines as the files marking each stage's end appear.

    The nightly flow runs in this thread; a polling thread watches the workspace (DVC writes
    every stage's outputs when the stage ends) and opens the next line when one closes.
    """

    def __init__(
        self,
        board: StageBoard,
        root: Path,
        stages: list[tuple[str, str | None]],
        note: Callable[[str], str] | None = None,
    ) -> None:
        self.board, self.root, self.stages = board, root, list(stages)
        self.note = note or (lambda _label: "")
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._poll, name="prlp-demo-watch", daemon=True)
        self._i = 0
        self._since = time.time() - 1.0

    def _fresh(self, marker: str | None) -> bool:
        if marker is None:
            return False
        path = self.root / marker
        return path.exists() and path.stat().st_mtime >= self._since

    def __enter__(self) -> Follower:
        self.board.start(self.stages[0][0])
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=5)

    def _advance(self) -> bool:
        label, marker = self.stages[self._i]
        if not self._fresh(marker):
            return False
        self.board.done(label, self.note(label))
        self._i += 1
        if self._i < len(self.stages):
            self.board.start(self.stages[self._i][0])
        return self._i < len(self.stages)

    def _poll(self) -> None:
        while not self._stop.wait(0.5):
            while self._i < len(self.stages) and self._advance():
                pass

    def finish(self, ok: bool, note: str = "") -> None:
        """Close the remaining lines: done if their output exists (or ``ok``), else failed."""
        self._stop.set()
        self._thread.join(timeout=5)
        while self._i < len(self.stages) and self._advance():
            pass
        for label, marker in self.stages[self._i :]:
            if ok or self._fresh(marker):
                self.board.done(label, note if marker is None else self.note(label))
            else:
                self.board.fail(label, note)  # the stage that broke; later ones never ran
                break
        self._i = len(self.stages)


def pipeline_stages(dataset: str) -> list[tuple[str, str | None]]:
    """(line, file marking its end) of the nightly flow's stages, in order."""
    ds = dataset
    if ds == "bags":
        first = (
            "nightly: ingest new bags, dvc add + push",
            "data/external/bags.json",  # written by the first stage of `dvc repro`
        )
    else:
        first = ("nightly: start, link the dataset", f"data/external/{ds}.json")
    return [
        first,
        (f"dvc repro: collect {ds} → tracks", f"data/interim/{ds}/tracks.parquet"),
        ("dvc repro: features (6.5 fps, TTC)", f"data/processed/{ds}/features.parquet"),
        ("dvc repro: train LSTM trajectory model", f"models/{ds}/trajectory.pt"),
        ("dvc repro: ADE study, LSTM vs CV", f"data/metrics/{ds}/trajectory.json"),
        ("dvc repro: risk levels (clustering)", f"data/metrics/{ds}/clustering.json"),
        ("dvc repro: SVM classifiers", f"data/metrics/{ds}/classifier.json"),
        ("dvc repro: end-to-end risk evaluation", f"data/metrics/{ds}/risk.json"),
        ("dvc repro: assemble predictor, merge metrics", "metrics/risk.json"),
        ("MLflow run, registry, promotion gate, report", None),
    ]
