"""Pedestrian trajectory prediction (paper section 2.2): LSTM, constant-velocity baseline, study.

The common predictor interface (used by the risk predictor and the registry): an object with
``t_pred: int``, ``input_columns: tuple[str, ...]``, ``fps: float`` and
``predict(histories) -> (n, t_pred, 2)`` where each history is a ``(t_i >= 2, len(input_columns))``
array of the most recent observed rows. :class:`LSTMPredictor` and
:class:`ConstantVelocityPredictor` implement it.

torch is imported only when a torch-backed name is first used, so
``from prlp.trajectory import ConstantVelocityPredictor`` stays light.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from prlp.trajectory.baseline import ConstantVelocityPredictor
from prlp.trajectory.windows import Windows, build_windows, input_columns

if TYPE_CHECKING:
    from prlp.trajectory.lstm import LSTMPredictor
    from prlp.trajectory.persistence import load_model, save_model
    from prlp.trajectory.study import evaluate_study
    from prlp.trajectory.training import fit_lstm

_LAZY = {
    "LSTMPredictor": "prlp.trajectory.lstm",
    "fit_lstm": "prlp.trajectory.training",
    "save_model": "prlp.trajectory.persistence",
    "load_model": "prlp.trajectory.persistence",
    "evaluate_study": "prlp.trajectory.study",
}

__all__ = [
    "ConstantVelocityPredictor",
    "LSTMPredictor",
    "Windows",
    "build_windows",
    "evaluate_study",
    "fit_lstm",
    "input_columns",
    "load_model",
    "save_model",
]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
