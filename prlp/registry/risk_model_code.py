"""Model-from-code entry of ``prlp-risk`` (MLflow stores this file instead of a pickle)."""

from mlflow.models import set_model

from prlp.registry.pyfunc import RiskModel

set_model(RiskModel())
