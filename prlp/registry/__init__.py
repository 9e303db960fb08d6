"""MLflow side of PRLP: run logging, model registration, the pyfunc risk model, promotion gate.

Modules (import them directly; this package imports nothing heavy):

* :mod:`prlp.registry.client`: client factory (tracking URI order, artifacts under the work
  dir), retry policy, :class:`~prlp.registry.client.RegistryUnavailableError`.
* :mod:`prlp.registry.tracking`: :func:`~prlp.registry.tracking.log_retrain` (parent run +
  child per dataset, params, metrics, figures, lineage).
* :mod:`prlp.registry.model_files`: the three models saved as pyfunc folders (formats,
  signature, the bundled prlp code).
* :mod:`prlp.registry.models`: their names, logging and all-or-nothing registration.
* :mod:`prlp.registry.gate`: the pure promotion rule (:func:`~prlp.registry.gate.decide`).
* :mod:`prlp.registry.lock`: the registry mutex the gate runs under.
* :mod:`prlp.registry.regate`: the audited re-gate (reason, who asked, records).
* :mod:`prlp.registry.candidate`: the candidate's metrics, read once, and the checks that they
  describe its predictor and its run's ``dvc.lock``.
* :mod:`prlp.registry.register`: :func:`~prlp.registry.register.register_and_gate` (log,
  register the bundle, gate it).
* :mod:`prlp.registry.promotion`: the gate applied to a version, the alias moves.
* :mod:`prlp.registry.serving`: the one safe loader of the risk model
  (:func:`~prlp.registry.serving.load_risk_model`: promoted versions only, no pickle, no foreign
  code), used by ``prlp predict`` and by the served pyfunc.
"""
