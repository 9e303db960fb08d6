"""The composed risk predictor of paper eq. 20: trajectory → predicted states → levels.

Trajectory model → features of predicted states → risk-level classifier → future risk-level
sequence.

:class:`RiskPredictor` is the one object shared by evaluation (``prlp risk evaluate``), the MLflow
pyfunc model and ``prlp predict``. For every observed state with at least ``min_obs`` frames of
history it predicts the next ``t_pred`` positions, derives their relative velocity (eqs. 2–3,
backward differences along the predicted path; see :meth:`RiskPredictor.predict_arrays` for
the first step) and TTC (eq. 4), and
classifies each predicted state with Φ_all (and Φ_ttc when present).

Histories come from the one history builder, :func:`prlp.history.build_histories` (segments cut
at gaps, ``min_obs``, ``max_obs``), in the predictor's ``view``: ``runtime`` (default, served:
inputs and current state from the causal columns ``x_c, y_c, ...``) or ``paper`` (whole-track
LOWESS). :func:`predict_positions` is the trajectory-only output of the same path (the
``prlp-trajectory`` pyfunc); :meth:`RiskPredictor.predict_arrays` is the composed step on
arrays (what a vehicle runs per frame, see ``benchmarks/bench_online.py``).

Output rows (``prlp.schema.RISK``): ``dataset, scene, track_id, frame, t`` of the *observed*
state, the horizon ``k`` (the predicted state is ``k`` frames, ``k / fps`` seconds, later), the
predicted ``x, y, vx, vy, ttc``, ``level`` (the SVM's one-vs-one vote, shifted towards
Dangerous/Alert by the classifier's warning operating point, :mod:`prlp.risk.operating_point`)
and ``p_<level>`` for the four levels (Platt-coupled probabilities of the unshifted SVM, so
``level`` need not be the most probable one; one-hot when the classifier has none). With Φ_ttc an
extra column ``level_ttc`` is added.

Saved as a directory of safe formats: ``predictor.json`` (config), ``trajectory.pt`` (torch
weights, ``weights_only`` loading, via :func:`prlp.trajectory.save_model`; absent for the
constant-velocity model), ``phi_all.skops``/``.json`` and optionally ``phi_ttc.skops``/``.json``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from prlp import LEVELS
from prlp.config import FeatureParams, IngestParams
from prlp.errors import InputError
from prlp.features.kinematics import relative_velocity, time_to_collision
from prlp.history import Histories, build_histories, infer_fps, view_columns
from prlp.io import atomic_dir, read_json, write_json
from prlp.predictor_config import FORMAT, checked_config, feature_settings, ingest_settings
from prlp.risk.classifier import LevelClassifier
from prlp.schema import empty, probability_columns, validate

STATE = ("x", "y", "vx", "vy", "ttc")  # canonical state columns (prlp.history.STATE)


@dataclass
class StatePredictions:
    """Array form of a prediction over a sorted features table.

    Attributes:
        table: The features table sorted by track and time (the row positions below refer to it).
        origin: Row of each observed state that got a prediction (n,).
        target: Row of the true state ``k`` frames later, or -1 past the segment end (n, T).
        states: Predicted ``x, y, vx, vy, ttc`` (n, T, 5).
        levels: Predicted level names (n, T).
        proba: Level probabilities in :data:`prlp.LEVELS` order (n, T, 4).
        levels_ttc: Φ_ttc level names (n, T) or None.
        current: Observed state ``x, y, vx, vy, ttc`` at each origin in the predictor's view
            (n, 5): what a vehicle knows now (the persistence baseline classifies it).
    """

    table: pd.DataFrame
    origin: np.ndarray
    target: np.ndarray
    states: np.ndarray
    levels: np.ndarray
    proba: np.ndarray
    levels_ttc: np.ndarray | None
    current: np.ndarray | None = None


def trajectory_histories(
    trajectory: Any, features: pd.DataFrame, min_obs: int, max_obs: int, view: str
) -> Histories:
    """The observed states and histories a trajectory model predicts from (the one rule).

    Args:
        trajectory: Model with ``input_columns`` and ``fps``.
        features: Features table.
        min_obs: Observed frames before the first prediction of a segment.
        max_obs: Most recent frames passed as history.
        view: ``runtime`` (causal inputs) or ``paper``.

    Raises:
        InputError: The features are at another frame rate than the model's.
    """
    _check_frame_rate(features, float(trajectory.fps))
    return build_histories(
        features,
        tuple(trajectory.input_columns),
        min_obs=min_obs,
        max_obs=max_obs,
        view=view,
        fps=float(trajectory.fps),
    )


def _check_frame_rate(features: pd.DataFrame, fps: float) -> None:
    """Refuse features built at another rate: velocities and horizons assume the model's."""
    try:
        rate = infer_fps(features)
    except InputError:  # no track has two frames: nothing will be predicted
        return
    if abs(rate - fps) > 0.01 * fps:
        raise InputError(
            f"the features are at {rate:g} fps but the model was trained at {fps:g} fps: "
            "build them with the model's feature settings (prlp predict does)"
        )


def predict_positions(
    trajectory: Any,
    features: pd.DataFrame,
    *,
    min_obs: int = 4,
    max_obs: int = 12,
    view: str = "runtime",
) -> pd.DataFrame:
    """Predicted positions after every observed state (the ``prlp-trajectory`` pyfunc output).

    Histories come from :func:`prlp.history.build_histories`, exactly as in
    :meth:`RiskPredictor.predict_states`, so the two served models agree row for row.

    Returns:
        Columns ``track_id, frame, k, x, y`` (frame = last observed frame, k = 1..t_pred).
    """
    hist = trajectory_histories(trajectory, features, min_obs, max_obs, view)
    t_pred = int(trajectory.t_pred)
    n = len(hist)
    xy = np.zeros((0, t_pred, 2))
    if n:
        xy = np.asarray(trajectory.predict(hist.histories()), dtype=float)
    keys = hist.table.iloc[hist.origin]
    return pd.DataFrame(
        {
            "track_id": np.repeat(keys["track_id"].astype(str).to_numpy(), t_pred),
            "frame": np.repeat(keys["frame"].to_numpy(), t_pred).astype("int64"),
            "k": np.tile(np.arange(1, t_pred + 1), n).astype("int64"),
            "x": xy[:, :, 0].ravel(),
            "y": xy[:, :, 1].ravel(),
        }
    )


def _check_histories(trajectory: Any, min_obs: int, max_obs: int) -> None:
    """Refuse history lengths other than those the trajectory model was trained on.

    A network reads its last ``max_obs`` rows and learned from histories of at least
    ``min_obs`` rows (its recorded training ``config``); serving it other lengths is not the
    model that was evaluated. The constant-velocity baseline records neither and takes any.

    Raises:
        InputError: Names both values of the length that differs.
    """
    trained = dict(getattr(trajectory, "config", None) or {})
    recorded = {"max_obs": getattr(trajectory, "max_obs", None), "min_obs": trained.get("min_obs")}
    asked = {"min_obs": min_obs, "max_obs": max_obs}
    differ = [
        f"{key} {asked[key]} (the model was trained with {value})"
        for key, value in recorded.items()
        if isinstance(value, int) and not isinstance(value, bool) and value != asked[key]
    ]
    if differ:
        raise InputError("history lengths differ from the trajectory model's: " + ", ".join(differ))


class RiskPredictor:
    """Trajectory predictor + risk-level classifiers → future risk-level sequences.

    Args:
        trajectory: Object with ``t_pred``, ``input_columns``, ``fps`` and
            ``predict(histories) -> (n, t_pred, 2)`` (LSTM or constant velocity).
        phi_all: Classifier of ``x, y, vx, vy, ttc`` states.
        phi_ttc: Optional classifier of TTC alone.
        min_obs: Observed frames before the first prediction (paper: 4).
        max_obs: Most recent frames passed as history.
        ttc_cap_s: TTC cap of predicted states (s).
        view: Where model inputs come from: ``runtime`` (the causal columns, what a vehicle
            has; the default and what is served) or ``paper`` (whole-track LOWESS).
    """

    def __init__(
        self,
        trajectory: Any,
        phi_all: LevelClassifier,
        phi_ttc: LevelClassifier | None = None,
        *,
        min_obs: int = 4,
        max_obs: int = 12,
        ttc_cap_s: float = 10.0,
        view: str = "runtime",
        features: FeatureParams | None = None,
        ingest: IngestParams | None = None,
    ) -> None:
        view_columns((), view)  # validates the view
        _check_histories(trajectory, int(min_obs), int(max_obs))
        for phi, columns in ((phi_all, STATE), (phi_ttc, ("ttc",))):
            if phi is not None and tuple(phi.features) != columns:
                raise InputError(
                    f"a classifier of {', '.join(phi.features)} cannot classify the predicted "
                    f"states: expected the columns {', '.join(columns)}"
                )
        self.trajectory = trajectory
        self.phi_all = phi_all
        self.phi_ttc = phi_ttc
        self.min_obs = int(min_obs)
        self.max_obs = int(max_obs)
        self.ttc_cap_s = float(ttc_cap_s)
        self.view = view
        # The feature settings the model was trained with: serving builds its inputs with them.
        self.features = features or FeatureParams(fps=self.fps, ttc_cap_s=self.ttc_cap_s)
        # The perception settings of its pipeline (None: not recorded): a bag served to it is
        # perceived with them, not with those of the folder it is served from.
        self.ingest = ingest
        if abs(self.features.fps - self.fps) > 1e-9 or self.features.ttc_cap_s != self.ttc_cap_s:
            raise InputError(
                f"feature settings (fps {self.features.fps}, TTC cap {self.features.ttc_cap_s}) "
                f"differ from the model's (fps {self.fps}, TTC cap {self.ttc_cap_s})"
            )

    @property
    def t_pred(self) -> int:
        """Prediction horizon (frames)."""
        return int(self.trajectory.t_pred)

    @property
    def fps(self) -> float:
        """Frame rate (Hz) of the trajectory model."""
        return float(self.trajectory.fps)

    def predict_arrays(
        self, histories: list[np.ndarray], last: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
        """The composed step on arrays: histories → states, levels, probabilities (eq. 20).

        Velocities are backward differences of the predicted path (eqs. 2-3, as the features
        are made). The first step's predecessor is the path's own linear back-extrapolation
        ``2 p_1 - p_2``, so ``v_1 = v_2``: differencing ``p_1`` against the observed
        (causal) position instead mixes two estimates, and their offset, divided by one frame
        (0.15 s), is a velocity error; measured on the demo fleet it doubled the Dangerous miss
        rate at horizon 1 (0.162 vs 0.072). For constant velocity both give the same velocity.
        ``last`` is used when the horizon is a single step.

        Args:
            histories: ``(t_i, c)`` model-input histories (oldest first).
            last: ``(n, 2)`` last observed position of each (the predecessor of a one-step
                prediction).

        Returns:
            ``states (n, T, 5)``, ``levels (n, T)``, ``proba (n, T, 4)``, ``levels_ttc`` or None.
        """
        n, t_pred = len(histories), self.t_pred
        xy = np.asarray(self.trajectory.predict(histories), dtype=float).reshape(n, t_pred, 2)
        first = 2 * xy[:, 0] - xy[:, 1] if t_pred >= 2 else np.asarray(last, dtype=float)
        path = np.concatenate([first[:, None, :], xy], axis=1)
        v = relative_velocity(path, 1.0 / self.fps)[:, 1:]
        ttc = time_to_collision(xy[..., 0], xy[..., 1], v[..., 0], v[..., 1], self.ttc_cap_s)
        states = np.concatenate([xy, v, ttc[..., None]], axis=2)
        flat = states.reshape(-1, 5)
        levels, proba = self.phi_all.predict_with_proba(flat)  # one decision pass
        levels, proba = levels.reshape(n, t_pred), proba.reshape(n, t_pred, len(LEVELS))
        levels_ttc = None
        if self.phi_ttc is not None:
            levels_ttc = self.phi_ttc.predict(flat[:, 4:5]).reshape(n, t_pred)
        return states, levels, proba, levels_ttc

    def predict_states(self, features: pd.DataFrame) -> StatePredictions:
        """Predicted states, levels and probabilities as arrays (see :class:`StatePredictions`)."""
        hist = trajectory_histories(
            self.trajectory, features, self.min_obs, self.max_obs, self.view
        )
        t_pred = self.t_pred
        target = hist.targets(t_pred)
        if len(hist) == 0:
            empty = np.zeros((0, t_pred))
            return StatePredictions(
                hist.table, hist.origin, target, np.zeros((0, t_pred, 5)), empty.astype(object),
                np.zeros((0, t_pred, len(LEVELS))), None, np.zeros((0, 5)),
            )  # fmt: skip
        current = hist.state(STATE)
        states, levels, proba, levels_ttc = self.predict_arrays(hist.histories(), current[:, :2])
        return StatePredictions(
            hist.table, hist.origin, target, states, levels, proba, levels_ttc, current
        )

    def predict(self, features: pd.DataFrame) -> pd.DataFrame:
        """Future risk-level sequences of every observed state (``prlp.schema.RISK`` table).

        Args:
            features: Features table (``prlp.schema.FEATURES``; only ``track_id, t``, the
                trajectory model's input columns and ``x, y`` are required, plus
                ``dataset, scene, frame`` for the output keys).

        Returns:
            One row per observed state with ≥ ``min_obs`` history and horizon ``k = 1..t_pred``.
        """
        sp = self.predict_states(features)
        n, t_pred = len(sp.origin), self.t_pred
        rows = np.repeat(sp.origin, t_pred)
        out = pd.DataFrame(
            {
                name: sp.table[name].to_numpy()[rows]
                for name in ("dataset", "scene", "track_id", "frame", "t")
                if name in sp.table.columns
            }
        )
        out["k"] = np.tile(np.arange(1, t_pred + 1), n)
        flat = sp.states.reshape(-1, 5)
        for j, name in enumerate(STATE):
            out[name] = flat[:, j]
        out["level"] = sp.levels.reshape(-1).astype(str)
        for column, values in probability_columns(sp.proba.reshape(-1, len(LEVELS))).items():
            out[column] = values
        if sp.levels_ttc is not None:
            out["level_ttc"] = sp.levels_ttc.reshape(-1).astype(str)
        if n == 0:  # nothing observed long enough: an empty table of the risk schema's types
            empty_table = empty("risk")
            if self.phi_ttc is not None:
                empty_table["level_ttc"] = pd.Series(dtype=str)
            return empty_table
        return validate(out, "risk", source="risk predictor")

    def save(self, directory: str | Path) -> Path:
        """Write the predictor to ``directory`` (safe formats only; see module docstring).

        The folder is replaced as a whole (:func:`prlp.io.atomic_dir`): it then holds exactly
        this predictor's files (no stale ``trajectory.pt`` of an earlier LSTM predictor under a
        constant-velocity one), and a failed save leaves the earlier folder as it was.

        Raises:
            InputError: ``directory`` holds files but no ``predictor.json`` (never replaced).
        """
        with atomic_dir(directory, marker="predictor.json", what="predictor") as tmp:
            self._write(tmp)
        return Path(directory)

    def _write(self, directory: Path) -> None:
        kind = "cv" if type(self.trajectory).__name__ == "ConstantVelocityPredictor" else "lstm"
        if kind == "lstm":
            from prlp.trajectory import save_model

            save_model(self.trajectory, directory / "trajectory.pt")
        self.phi_all.save(directory, "phi_all")
        if self.phi_ttc is not None:
            self.phi_ttc.save(directory, "phi_ttc")
        config = {
            "format": FORMAT,
            "trajectory": kind,
            "t_pred": self.t_pred,
            "fps": self.fps,
            "input_columns": list(self.trajectory.input_columns),
            "min_obs": self.min_obs,
            "max_obs": self.max_obs,
            "ttc_cap_s": self.ttc_cap_s,
            "view": self.view,
            "features": self.features.model_dump(mode="json"),
            **({"ingest": self.ingest.model_dump(mode="json")} if self.ingest else {}),
            "phi_ttc": self.phi_ttc is not None,
            "levels": list(LEVELS),
        }
        write_json(config, directory / "predictor.json")

    @classmethod
    def load(cls, directory: str | Path) -> RiskPredictor:
        """Load a predictor written by :meth:`save` (a served predictor: runtime view only).

        Raises:
            InputError: Missing files, an unknown format, a malformed config (a ``paper``-view
                predictor reads whole-track smoothed inputs, which hold the future: never
                served) or an untrusted classifier type.
        """
        directory = Path(directory)
        config = checked_config(read_json(directory / "predictor.json"), directory)
        features = feature_settings(config["features"], directory / "predictor.json")
        ingest = (
            ingest_settings(config["ingest"], directory / "predictor.json")
            if "ingest" in config
            else None
        )
        if config["trajectory"] == "lstm":
            from prlp.trajectory import load_model

            trajectory = load_model(directory / "trajectory.pt")
        else:
            from prlp.trajectory import ConstantVelocityPredictor

            trajectory = ConstantVelocityPredictor(
                t_pred=config["t_pred"],
                fps=config["fps"],
                input_columns=tuple(config["input_columns"]),
            )
        phi_ttc = LevelClassifier.load(directory, "phi_ttc") if config["phi_ttc"] else None
        return cls(
            trajectory,
            LevelClassifier.load(directory, "phi_all"),
            phi_ttc,
            min_obs=config["min_obs"],
            max_obs=config["max_obs"],
            ttc_cap_s=config["ttc_cap_s"],
            view=config["view"],
            features=features,
            ingest=ingest,
        )
