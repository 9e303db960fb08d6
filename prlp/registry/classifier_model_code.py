"""Model-from-code entry of ``prlp-risk-classifier`` (MLflow stores this file, not a pickle)."""

from mlflow.models import set_model

from prlp.registry.pyfunc import ClassifierModel

set_model(ClassifierModel())
