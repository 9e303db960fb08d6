"""Safe loading of the risk model: only promoted versions, only from safe artifacts, no code run.

``prlp predict`` (and anything else that serves ``prlp-risk``) loads a model through
:func:`load_risk_model`, never through ``mlflow.pyfunc.load_model``, which would unpickle a
``python_model.pkl`` or execute whatever code file a model carries. What is accepted:

* a folder written by :meth:`prlp.predictor.RiskPredictor.save` (``predictor.json``);
* ``models:/prlp-risk@<alias>`` or ``models:/prlp-risk/<version>``: the version must be fully
  registered (``prlp.status=registered``), **promoted by the gate**
  (``prlp.gate.decision=promoted``), not replaced by a re-gate and not failed by a re-check,
  and ``@champion`` must name the version the gate made champion (``prlp.gate.champion``), or
  it is refused;
* a downloaded ``prlp-risk`` model folder (``MLmodel``).

Every MLmodel is checked before anything in it is read (:func:`verify_model_dir`): exactly one
flavor, ``python_function``, loaded by MLflow's models-from-code loader from
``risk_model_code.py``; a ``python_model`` pickle (cloudpickle), a foreign ``loader_module``,
another predictor class or an artifact path leaving the folder is refused with
:class:`~prlp.errors.UnsafeModelError`. The predictor is then read from the model's
``predictor`` artifact by :func:`load_predictor` (torch ``weights_only``, skops with the
classifier allow-list): the installed prlp code runs, not the code stored with the model.

``mlflow models serve`` goes through the same :func:`load_predictor` (the pyfunc's
``load_context``, :class:`prlp.registry.pyfunc.RiskModel`).
"""

from __future__ import annotations

import re
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from prlp.errors import InputError, UnsafeModelError, located

if TYPE_CHECKING:
    from mlflow import MlflowClient
    from mlflow.entities.model_registry import ModelVersion

    from prlp.config import MlflowParams
    from prlp.predictor import RiskPredictor

RISK_MODEL = "prlp-risk"
CHAMPION_ALIAS = "champion"
CHAMPION_TAG = "prlp.gate.champion"
"""Registered-model tag: the version the gate last made champion (the alias must name it)."""
SUPERSEDED_TAG = "prlp.gate.superseded_by"
"""Version tag of a champion an audited re-gate replaced (never served)."""
PREDICTOR_CLASS = "prlp.predictor:RiskPredictor"
"""The only predictor class a ``prlp-risk`` model may name (``model_config.predictor_class``)."""
CODE_FILE = "risk_model_code.py"
CODE_LOADER = "mlflow.pyfunc.loaders.code_model"
_URI = re.compile(r"^models:/(?P<name>[^/@]+)(?:@(?P<alias>[\w-]+)|/(?P<version>\d+))$")


def load_risk_model(uri: str | Path, params: MlflowParams | None = None) -> RiskPredictor:
    """Load the risk model behind ``uri`` safely (see the module docstring).

    Args:
        uri: A saved predictor folder, a ``prlp-risk`` model folder, or
            ``models:/prlp-risk@alias`` / ``models:/prlp-risk/N``.
        params: The ``mlflow`` section (tracking store, retries, timeouts).

    Returns:
        The predictor (``predict(features) -> risk table``).

    Raises:
        InputError: Neither a folder nor a registry URI.
        UnsafeModelError: Not promoted, not fully registered, a pickle, a foreign loader.
        RegistryUnavailableError: The tracking server did not answer.
    """
    text = str(uri)
    path = Path(text)
    if path.is_dir():
        if (path / "predictor.json").exists():
            return load_predictor(path)
        if (path / "MLmodel").exists():
            return load_predictor(verify_model_dir(path))
    match = _URI.match(text)
    if match is None:
        if ":/" in text:
            raise UnsafeModelError(
                located(
                    text,
                    f"only registered versions of {RISK_MODEL} are loaded "
                    f"(models:/{RISK_MODEL}@champion or models:/{RISK_MODEL}/<version>)",
                )
            )
        raise InputError(located(text, "neither an MLflow model URI nor a saved predictor folder"))
    if match["name"] != RISK_MODEL:
        raise UnsafeModelError(located(text, f"not the {RISK_MODEL} model"))
    from prlp.config import MlflowParams
    from prlp.registry.client import check_reachable, make_client

    params = params or MlflowParams()
    client = make_client(params)
    check_reachable(client, params)
    version = promoted_version(client, text, params, alias=match["alias"], number=match["version"])
    return _download_and_load(client, version, params, text)


def promoted_version(
    client: MlflowClient,
    uri: str,
    params: MlflowParams,
    *,
    alias: str | None = None,
    number: str | None = None,
) -> ModelVersion:
    """The ``prlp-risk`` version named by an alias or a number, if the gate promoted it.

    Raises:
        UnsafeModelError: No such version/alias, not fully registered, or not promoted.
    """
    from mlflow.exceptions import MlflowException

    from prlp.registry.client import with_retries

    try:
        if alias is not None:
            mv = with_retries(
                lambda: client.get_model_version_by_alias(RISK_MODEL, alias),
                "resolve the alias",
                params,
                client.tracking_uri,
            )
        else:
            mv = with_retries(
                lambda: client.get_model_version(RISK_MODEL, str(number)),
                "read the model version",
                params,
                client.tracking_uri,
            )
    except MlflowException as exc:
        what = (
            f"no version of {RISK_MODEL} has the alias {alias!r} (see prlp registry show)"
            if alias is not None
            else f"{RISK_MODEL} has no version {number}"
        )
        raise UnsafeModelError(located(uri, f"{what} ({exc.error_code})")) from exc
    tags = dict(mv.tags or {})
    status = tags.get("prlp.status")
    if status != "registered":
        raise UnsafeModelError(
            located(uri, f"version {mv.version} is not fully registered (prlp.status={status!r})")
        )
    decision = tags.get("prlp.gate.decision")
    if decision != "promoted":
        raise UnsafeModelError(
            located(
                uri,
                f"version {mv.version} was not promoted by the gate "
                f"(prlp.gate.decision={decision!r}); only promoted versions are loaded",
            )
        )
    superseded = tags.get(SUPERSEDED_TAG)
    if superseded:
        raise UnsafeModelError(
            located(
                uri,
                f"version {mv.version} was replaced by an audited re-gate because its numbers "
                f"could not be trusted ({superseded}); it is no longer served",
            )
        )
    if tags.get("prlp.gate.recheck.decision") == "rejected":
        raise UnsafeModelError(
            located(
                uri,
                f"version {mv.version} failed its re-check on "
                f"{tags.get('prlp.gate.recheck.time', '?')} "
                f"({tags.get('prlp.gate.recheck.reason', 'no reason recorded')}); a model that "
                "no longer meets the gate's rules is not served",
            )
        )
    if alias == CHAMPION_ALIAS:
        registered = with_retries(
            lambda: client.get_registered_model(RISK_MODEL),
            "read the registered model",
            params,
            client.tracking_uri,
        )
        gated = (registered.tags or {}).get(CHAMPION_TAG)
        if gated != str(mv.version):
            raise UnsafeModelError(
                located(
                    uri,
                    f"the {CHAMPION_ALIAS} alias points at version {mv.version} but the gate "
                    f"last made version {gated or 'none'} champion ({CHAMPION_TAG}): an alias "
                    "moved outside the gate is not served",
                )
            )
    return mv


def _download_and_load(
    client: MlflowClient, version: ModelVersion, params: MlflowParams, uri: str
) -> RiskPredictor:
    import mlflow.artifacts

    from prlp.registry.client import with_retries

    with tempfile.TemporaryDirectory(prefix="prlp-model-") as tmp:
        local = with_retries(  # the version's source, not models:/ (which uses the global URI)
            lambda: mlflow.artifacts.download_artifacts(
                artifact_uri=version.source, dst_path=tmp, tracking_uri=client.tracking_uri
            ),
            "download the model",
            params,
            client.tracking_uri,
        )
        try:
            return load_predictor(verify_model_dir(Path(local)))
        except UnsafeModelError as exc:
            raise UnsafeModelError(f"{uri} (version {version.version}): {exc}") from exc


def verify_model_dir(directory: Path) -> Path:
    """Check a ``prlp-risk`` MLmodel folder without running or unpickling anything.

    Args:
        directory: The model folder (``MLmodel`` inside).

    Returns:
        The folder of the model's ``predictor`` artifact.

    Raises:
        UnsafeModelError: The MLmodel is not a models-from-code ``prlp-risk`` pyfunc.
    """
    import yaml

    mlmodel = directory / "MLmodel"
    try:
        spec = yaml.safe_load(mlmodel.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise UnsafeModelError(located(mlmodel, f"unreadable MLmodel ({exc})")) from exc
    flavors = spec.get("flavors") if isinstance(spec, Mapping) else None
    if not isinstance(flavors, Mapping) or set(flavors) != {"python_function"}:
        names = sorted(flavors) if isinstance(flavors, Mapping) else []
        raise UnsafeModelError(
            located(mlmodel, f"flavors {names}: a prlp-risk model has exactly python_function")
        )
    pyfunc = flavors["python_function"]
    if not isinstance(pyfunc, Mapping):
        raise UnsafeModelError(located(mlmodel, "python_function flavor is not a mapping"))
    if "python_model" in pyfunc:
        raise UnsafeModelError(
            located(
                mlmodel,
                f"python_model {pyfunc['python_model']!r} is a pickle (cloudpickle): refusing to "
                "unpickle it; prlp-risk models are saved as models from code",
            )
        )
    loader = pyfunc.get("loader_module")
    if loader != CODE_LOADER:
        raise UnsafeModelError(
            located(mlmodel, f"foreign loader_module {loader!r} (expected {CODE_LOADER})")
        )
    code = str(pyfunc.get("model_code_path") or "")
    if Path(code).name != CODE_FILE:
        raise UnsafeModelError(
            located(mlmodel, f"model code {code!r} is not the prlp-risk entry {CODE_FILE}")
        )
    config = pyfunc.get("config") or {}
    cls = config.get("predictor_class", PREDICTOR_CLASS) if isinstance(config, Mapping) else None
    if cls != PREDICTOR_CLASS:
        raise UnsafeModelError(
            located(mlmodel, f"predictor_class {cls!r} is not allowed (only {PREDICTOR_CLASS})")
        )
    artifacts = pyfunc.get("artifacts")
    entry = artifacts.get("predictor") if isinstance(artifacts, Mapping) else None
    rel = entry.get("path") if isinstance(entry, Mapping) else None
    if not isinstance(rel, str) or not rel:
        raise UnsafeModelError(located(mlmodel, "no predictor artifact"))
    root = directory.resolve()
    target = (root / rel).resolve()
    if not target.is_relative_to(root) or not target.is_dir():
        raise UnsafeModelError(
            located(mlmodel, f"predictor artifact {rel!r} is not a folder inside the model")
        )
    return target


def load_predictor(directory: Path, config: Mapping[str, Any] | None = None) -> RiskPredictor:
    """Read a saved ``RiskPredictor`` from safe formats (the one loader of serving and the CLI).

    Args:
        directory: Folder written by :meth:`prlp.predictor.RiskPredictor.save`.
        config: The pyfunc's model config (``predictor_class`` must be the allowed one).

    Raises:
        UnsafeModelError: Another predictor class is named.
        InputError: The folder is not a saved predictor (or holds an untrusted type).
    """
    cls = (config or {}).get("predictor_class", PREDICTOR_CLASS)
    if cls != PREDICTOR_CLASS:
        raise UnsafeModelError(
            located(directory, f"predictor_class {cls!r} is not allowed (only {PREDICTOR_CLASS})")
        )
    from prlp.predictor import RiskPredictor

    return RiskPredictor.load(directory)
