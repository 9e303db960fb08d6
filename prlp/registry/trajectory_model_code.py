"""Model-from-code entry of ``prlp-trajectory`` (MLflow stores this file instead of a pickle)."""

from mlflow.models import set_model

from prlp.registry.pyfunc import TrajectoryModel

set_model(TrajectoryModel())
