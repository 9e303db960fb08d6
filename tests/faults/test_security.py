"""Security: models load only through safe formats, services bind to 127.0.0.1, no secrets.

* A pickled or otherwise malicious model file is refused (torch ``weights_only=True``, skops with
  the classifier allow-list) and its payload never runs.
* Nothing in the code loads with ``pickle``/``joblib``/``cloudpickle`` or calls ``torch.load``
  without ``weights_only=True``; the registered classifier is stored as skops.
* Every port the compose stack publishes is bound to 127.0.0.1; host-side scripts start servers
  on 127.0.0.1; the package itself never binds 0.0.0.0.
* No key, token or password in any file git would commit, and ``.env`` is git-ignored.
"""

from __future__ import annotations

import os
import pickle
import re
import subprocess
import zipfile
from pathlib import Path

import pytest
import yaml

from prlp.errors import InputError

REPO = Path(__file__).resolve().parents[2]


class Payload:
    """Unpickling this runs ``os.system``: it writes a marker file."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def test_pickled_trajectory_model_is_refused_and_its_payload_never_runs(tmp_path):
    import torch

    from prlp.trajectory.persistence import load_model

    marker = tmp_path / "pwned"
    model = tmp_path / "trajectory.pt"
    torch.save({"config": {"format": "prlp.trajectory.lstm/1"}, "x": Payload(marker)}, model)
    with pytest.raises(InputError, match=r"trajectory.pt: not a PRLP trajectory model"):
        load_model(model)
    assert not marker.exists()
    plain = tmp_path / "plain.pt"
    plain.write_bytes(pickle.dumps(Payload(marker)))
    with pytest.raises(InputError, match="not a PRLP trajectory model"):
        load_model(plain)
    assert not marker.exists()


def test_skops_classifier_with_an_untrusted_type_is_refused(registry_setup, tmp_path):
    import skops.io as sio
    from sklearn.pipeline import Pipeline
    from sklearn.preprocessing import FunctionTransformer

    from prlp.risk.classifier import LevelClassifier

    _, predictor, _, _, _ = registry_setup
    good = LevelClassifier.load(predictor, "phi_all")  # the real one loads
    evil = Pipeline([("f", FunctionTransformer(os.system)), ("svm", good.pipeline[-1])])
    target = tmp_path / "phi_all.skops"
    sio.dump(evil, target)
    (tmp_path / "phi_all.json").write_text((predictor / "phi_all.json").read_text())
    with pytest.raises(InputError, match=r"phi_all.skops: refusing untrusted type\(s\)") as info:
        LevelClassifier.load(tmp_path, "phi_all")
    assert "FunctionTransformer" in str(info.value) or "system" in str(info.value)
    # a pickle renamed .skops is not a skops file
    target.write_bytes(pickle.dumps(Payload(tmp_path / "pwned")))
    with pytest.raises(InputError, match="not a skops file"):
        LevelClassifier.load(tmp_path, "phi_all")
    assert not (tmp_path / "pwned").exists()


def test_a_skops_schema_naming_a_hidden_type_is_refused(registry_setup, tmp_path):
    """The allow-list is checked on every type the file names, not only skops' own list."""
    from prlp.risk.classifier import LevelClassifier

    _, predictor, _, _, _ = registry_setup
    src = predictor / "phi_all.skops"
    dst = tmp_path / "phi_all.skops"
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "schema.json":
                data = data.replace(b'"__module__": "sklearn.svm._classes"', b'"__module__": "os"')
            zout.writestr(item, data)
    (tmp_path / "phi_all.json").write_text((predictor / "phi_all.json").read_text())
    with pytest.raises(InputError, match="refusing untrusted type"):
        LevelClassifier.load(tmp_path, "phi_all")


def _sources() -> list[Path]:
    return [p for d in ("prlp", "flows") for p in (REPO / d).rglob("*.py")]


def test_no_unsafe_deserialization_in_the_code():
    unsafe = re.compile(
        r"\b(pickle|cPickle|dill|cloudpickle|joblib)\.loads?\(|\bimport (dill|cloudpickle)\b"
    )
    bad = []
    for path in _sources():
        text = path.read_text()
        bad += [f"{path}: {m.group(0)}" for m in unsafe.finditer(text)]
        for call in re.finditer(r"torch\.load\(([^)]*)\)", text):
            if "weights_only=True" not in call.group(1):
                bad.append(f"{path}: torch.load without weights_only=True")
        if "skops" in text:
            for call in re.finditer(r"sio\.load\(([^)]*)\)", text):
                if "trusted=" not in call.group(1):
                    bad.append(f"{path}: skops load without an explicit trusted list")
    assert not bad, bad


def test_no_code_path_loads_a_model_through_mlflow_loaders():
    """mlflow.pyfunc.load_model unpickles python_model.pkl: the platform uses its safe loader."""
    call = re.compile(
        r"\bmlflow\.(pyfunc|sklearn|pytorch)\.load_model\(|\bload_model\(\s*[\"']models:/"
    )
    bad = [f"{p}: {m.group(0)}" for p in _sources() for m in call.finditer(p.read_text())]
    assert not bad, bad


def test_a_model_config_cannot_pick_the_code_that_runs():
    from prlp.errors import UnsafeModelError
    from prlp.registry.pyfunc import load_class
    from prlp.registry.serving import load_predictor

    assert load_class("prlp.predictor:RiskPredictor").__name__ == "RiskPredictor"
    for spec in ("os:system", "builtins:eval", "pickle:loads", "prlp.cli:main"):
        with pytest.raises(UnsafeModelError, match="not an allowed prlp class"):
            load_class(spec)
    with pytest.raises(UnsafeModelError, match="is not allowed"):
        load_predictor(REPO, {"predictor_class": "subprocess:Popen"})


def test_registered_classifier_is_stored_as_skops(registry_setup, tmp_path):
    from prlp.registry.model_files import save_classifier_model
    from prlp.risk.classifier import LevelClassifier

    _, predictor, _, _, _ = registry_setup
    save_classifier_model(LevelClassifier.load(predictor, "phi_all"), tmp_path / "clf")
    mlmodel = yaml.safe_load((tmp_path / "clf" / "MLmodel").read_text())
    assert "python_function" in mlmodel["flavors"] and "sklearn" not in mlmodel["flavors"]
    assert list((tmp_path / "clf").rglob("phi_all.skops"))  # the classifier itself: skops
    assert not list((tmp_path / "clf").rglob("*.pkl"))


def test_services_are_bound_to_loopback_by_default():
    compose = yaml.safe_load((REPO / "infra" / "compose.yaml").read_text())
    published = []
    for name, service in compose["services"].items():
        for port in service.get("ports", []):
            spec = port if isinstance(port, str) else f"{port.get('host_ip', '')}:{port}"
            published.append((name, spec))
            assert str(spec).startswith("127.0.0.1:"), f"{name} publishes {spec} beyond loopback"
    assert published, "the compose file publishes no port at all?"
    for script in (REPO / "infra" / "scripts").glob("*.sh"):
        for line in script.read_text().splitlines():
            if re.search(r"\b(server|serve)\b.*--host", line):
                assert "--host 127.0.0.1" in line, f"{script.name}: {line.strip()}"
    for path in _sources():
        assert "0.0.0.0" not in path.read_text(), f"{path} binds all interfaces"
    # the MLflow/Prefect helpers of the tests and the docs use loopback too
    assert '"--host", "127.0.0.1"' in (REPO / "tests" / "test_registry_support.py").read_text()


_SECRET_PATTERNS = {
    "private key": re.compile(r"-----BEGIN (RSA |EC |OPENSSH |DSA |PGP )?PRIVATE KEY"),
    "AWS access key id": re.compile(r"\bAKIA[0-9A-Z]{16}\b"),
    "GitHub token": re.compile(
        r"\b(ghp|gho|ghs|ghu)_[A-Za-z0-9]{30,}|github_pat_[A-Za-z0-9_]{30,}"
    ),
    "Slack token": re.compile(r"\bxox[abprs]-[A-Za-z0-9-]{10,}"),
    "assigned secret": re.compile(
        r"(?i)\b[\w.-]*(password|passwd|secret|token|api_key|apikey|access_key)[\w.-]*"
        r"[ \t]*[:=][ \t]*['\"]?([A-Za-z0-9/+=_.@!%-]{6,})"
    ),
    "credentials in a URL": re.compile(r"://[\w.%-]+:([^@\s/${}]{4,})@"),
}
# Placeholders, shell expansions, and the throwaway credentials of the local end-to-end script
# (infra/scripts/e2e_local.sh starts its servers on 127.0.0.1 for one run only).
_PLACEHOLDER = re.compile(
    r"(?i)^(\$|\{|<|\?|change-?me|example|dummy|xxx|\*+|none|null|env\b|e2e-|test)"
)


def find_secrets(text: str) -> list[str]:
    """Secret-looking strings in ``text`` (placeholders like ``change-me``/``${VAR}`` excluded)."""
    hits = []
    for name, pattern in _SECRET_PATTERNS.items():
        for m in pattern.finditer(text):
            value = m.group(m.lastindex) if m.lastindex else m.group(0)
            if name in ("assigned secret", "credentials in a URL"):
                if _PLACEHOLDER.match(value) or re.fullmatch(r"[A-Z_][A-Z0-9_]*", value):
                    continue  # an env var name or a placeholder, not a value
                if re.fullmatch(r"[\w.]+\(.*|[\w.]+\[.*|\w+\.\w+.*", value):
                    continue  # code: a call, an index, an attribute
            hits.append(f"{name}: {m.group(0)[:60]}")
    return hits


def test_secret_scanner_finds_planted_secrets():
    # built by concatenation so that this file itself holds no secret-looking string
    assert find_secrets("aws_secret_access_key = " + "wJalrXUtnFEMI/K7MDENG/bPxRfiCY")
    assert find_secrets("url: postgresql://prlp:" + "hunter2hunter2@db:5432/x")
    assert find_secrets("-----BEGIN RSA " + "PRIVATE KEY-----")
    assert find_secrets("token: ghp_" + "a" * 36)
    assert not find_secrets("POSTGRES_PASSWORD=change-me-postgres")
    assert not find_secrets("password: ${POSTGRES_PASSWORD:?set it}")
    assert not find_secrets("postgresql+asyncpg://prlp:${POSTGRES_PASSWORD}@postgres:5432/prefect")


def test_no_secrets_in_files_git_would_commit():
    files = subprocess.run(
        ["git", "ls-files", "--cached", "--others", "--exclude-standard"],
        cwd=REPO, capture_output=True, text=True, check=True,
    ).stdout.splitlines()  # fmt: skip
    assert files
    hits = []
    for name in files:
        path = REPO / name
        if not path.is_file() or path.stat().st_size > 2_000_000:
            continue
        try:
            text = path.read_text()
        except UnicodeDecodeError:
            continue  # binary
        hits += [f"{name}: {h}" for h in find_secrets(text)]
    assert not hits, hits
    for env_file in (".env", "infra/.env"):
        ignored = subprocess.run(["git", "check-ignore", "-q", env_file], cwd=REPO, check=False)
        assert ignored.returncode == 0, f"{env_file} is not git-ignored"
    assert ".env" not in files and "infra/.env" not in files
