# PRLP pipeline (DVC 3). `dvc repro` runs it; `dvc exp run -S trajectory.epochs=10` tries a change.
#
# Every step runs once per dataset of `datasets` in params.yaml (foreach), writing per-dataset
# outputs (DVC forbids two stages writing one file); the last stage merges the per-dataset
# metrics into metrics/<step>.json, one top-level key per dataset. Layout:
#   data/external/<ds>        link to the dataset's source (public data, or the bags' partitions)
#   data/interim/tracks/      per-bag tracks partitions <bag_id>.parquet (written by the ingest)
#   data/interim/<ds>/        tracks.parquet (+ bags.json: the bag ids behind the bags dataset)
#   data/processed/<ds>/      features.parquet
#   data/metrics/<ds>/        per-dataset metrics parts (<step>.json, key = <ds>)
#   models/<ds>/              trajectory.pt, clusters.json (+ labels), classifier/, predictor/
#   metrics/<step>.json       merged metrics, one key per dataset (git-tracked)
#   metrics/summary/<ds>.json headline scalars: the DVC metrics (`dvc metrics show/diff`)
#   metrics/speed/<ds>.json   measured speeds (obs/s, predictions/s): NOT declared here, on purpose:
#                             they depend on the machine, so they stay out of dvc.lock
#   plots/                    plot data and figures (git-tracked), `dvc plots show --json`
#
# Every command is the `prlp` CLI, one process per stage (no stage starts a second Python).
# Commands run the first `prlp` on PATH: activate the venv (`. .venv/bin/activate`) or use
# `make repro`, `prlp.pipeline.runner.run_dvc` or the flows, which put .venv/bin first on PATH
# and pin the BLAS/OpenMP threads to one (byte-identical outputs on any core count).
# Every command loads and validates the WHOLE params.yaml, so a bad key stops the first stage.
# Code deps: every module a stage's command imports is a dependency of the stage (the CLI's own
# files prlp/__init__.py, cli.py, commands/ included), so a code change reruns exactly the stages
# that run it; tests/test_dvc_params.py checks this against the imports of each command.

stages:
  # Validate params.yaml and link data/external/<ds> to the dataset's source: the public data
  # under $PRLP_SHARED_DATA (default ../shared/data), or for `bags` the per-bag tracks partitions
  # the ingest wrote (data/interim/tracks, `dvc add`-ed by the ingest flow). DVC cannot read
  # environment variables, so this cheap stage runs every time; its marker output never
  # changes, so nothing downstream reruns unless the data behind the link changed.
  sources:
    foreach: ${datasets}
    do:
      cmd: prlp pipeline sources ${item} -o data/external/${item}.json --params params.yaml
      always_changed: true
      deps:
        - prlp/__init__.py
        - prlp/cli.py
        - prlp/commands
        - prlp/config.py
        - prlp/errors.py
        - prlp/io.py
        - prlp/paths.py
        - prlp/pipeline/__init__.py
        - prlp/pipeline/runner.py
        - prlp/pipeline/sources.py
      params:
        - datasets
      outs:
        - data/external/${item}.json:
            cache: false

  # Source → tracks table (vehicle frame): the KITTI/VCI adapters (prlp.datasets), or for bags
  # the ingest's partition set read by prlp.bags.partitions.collect_tracks: bags are perceived
  # once, by the ingest, never again here. The stage declares the params of the adapters (one
  # foreach body serves all datasets); a change reruns the cheap imports, and the downstream
  # stages only if a tracks table actually changed.
  import:
    foreach: ${datasets}
    do:
      cmd: prlp pipeline import ${item} -o data/interim/${item} --params params.yaml
      deps:
        - data/external/${item}.json
        - data/external/${item}
        - prlp/__init__.py
        - prlp/cli.py
        - prlp/commands
        - prlp/config.py
        - prlp/errors.py
        - prlp/bags/__init__.py
        - prlp/bags/partitions.py
        - prlp/datasets
        - prlp/io.py
        - prlp/paths.py
        - prlp/pipeline/__init__.py
        - prlp/pipeline/runner.py
        - prlp/pipeline/sources.py
        - prlp/pipeline/stages.py
        - prlp/schema.py
        - prlp/timeseries.py
      params:
        - import
      outs:
        - data/interim/${item}

  # Tracks → features: 6.5 fps resampling, LOWESS smoothing, relative velocity, TTC.
  features:
    foreach: ${datasets}
    do:
      cmd: >-
        prlp features data/interim/${item}/tracks.parquet
        -o data/processed/${item}/features.parquet --params params.yaml
      deps:
        - data/interim/${item}/tracks.parquet
        - prlp/__init__.py
        - prlp/cli.py
        - prlp/commands
        - prlp/config.py
        - prlp/errors.py
        - prlp/features
        - prlp/history.py
        - prlp/io.py
        - prlp/schema.py
        - prlp/timeseries.py
      params:
        - features
      outs:
        - data/processed/${item}/features.parquet

  # The production LSTM trajectory predictor (paper section 2.2), trained on every window.
  train_lstm:
    foreach: ${datasets}
    do:
      # serves what the study's runtime-view audit folds chose: the LSTM, or constant velocity
      cmd: >-
        prlp trajectory train data/processed/${item}/features.parquet
        -o models/${item}/trajectory.pt --study data/metrics/${item}/trajectory.json
        --dataset ${item} --params params.yaml
      deps:
        - data/processed/${item}/features.parquet
        - data/metrics/${item}/trajectory.json
        - prlp/__init__.py
        - prlp/cli.py
        - prlp/commands
        - prlp/config.py
        - prlp/errors.py
        - prlp/history.py
        - prlp/io.py
        - prlp/parallel.py
        - prlp/protocol.py
        - prlp/schema.py
        - prlp/trajectory
      params:
        - seed
        # the whole section: the model file records it
        - trajectory
      outs:
        - models/${item}/trajectory.pt

  # ADE/FDE study of the LSTM against constant velocity, T_pred = 1..8 (paper Fig. 7).
  evaluate_lstm:
    foreach: ${datasets}
    do:
      cmd: >-
        prlp trajectory evaluate data/processed/${item}/features.parquet --dataset ${item}
        -o data/metrics/${item}/trajectory.json --plots-dir plots --params params.yaml
      deps:
        - data/processed/${item}/features.parquet
        - prlp/__init__.py
        - prlp/cli.py
        - prlp/commands
        - prlp/config.py
        - prlp/errors.py
        - prlp/history.py
        - prlp/io.py
        - prlp/parallel.py
        - prlp/protocol.py
        - prlp/schema.py
        - prlp/trajectory
      params:
        - seed
        - trajectory
      outs:
        - data/metrics/${item}/trajectory.json
      plots:
        - plots/trajectory_${item}.png:
            cache: false
        - plots/trajectory_${item}.csv:
            cache: false
            template: ade          # .dvc/plots/ade.json: LSTM and CV curves from one CSV
            x: t_pred
            y: ade_lstm
            title: ADE against the prediction horizon (${item})
            x_label: T_pred (frames)
            y_label: ADE (m)

  # Risk levels (paper section 2.3): K sweep, KPCA-KMC / spectral clustering of S_all, S_p, S_v,
  # S_TTC, levels named from their centroids. Figs. 8-12 under plots/clustering/<ds>/.
  cluster:
    foreach: ${datasets}
    do:
      cmd: >-
        prlp risk cluster data/processed/${item}/features.parquet --dataset ${item}
        -o models/${item}/clusters.json --metrics data/metrics/${item}/clustering.json
        --plots-dir plots/clustering --params params.yaml
      deps:
        - data/processed/${item}/features.parquet
        - data/reference  # risk.reference lives here (prlp.config.REFERENCE_DIR)
        - prlp/__init__.py
        - prlp/cli.py
        - prlp/commands
        - prlp/config.py
        - prlp/errors.py
        - prlp/io.py
        - prlp/parallel.py
        - prlp/protocol.py
        - prlp/report
        - prlp/risk
        - prlp/schema.py
      params:
        - seed
        - risk
      outs:
        - models/${item}/clusters.json
        - models/${item}/clusters.labels.parquet
        - data/metrics/${item}/clustering.json
      plots:
        - plots/clustering/${item}:
            cache: false

  # Kernel-SVM classifiers Φ_all and Φ_ttc (Tables II/III): CV accuracy per kernel, the chosen
  # kernels saved with skops. Their measured speeds go to metrics/speed/<ds>.json (undeclared).
  train_svm:
    foreach: ${datasets}
    do:
      cmd: >-
        prlp risk train data/processed/${item}/features.parquet --dataset ${item}
        --clusters models/${item}/clusters.json -o models/${item}/classifier
        --metrics data/metrics/${item}/classifier.json --params params.yaml
      deps:
        - data/processed/${item}/features.parquet
        - models/${item}/clusters.json
        - models/${item}/clusters.labels.parquet
        - prlp/__init__.py
        - prlp/cli.py
        - prlp/commands
        - prlp/config.py
        - prlp/errors.py
        - prlp/features
        - prlp/history.py
        - prlp/io.py
        - prlp/parallel.py
        - prlp/predictor.py
        - prlp/predictor_config.py
        - prlp/protocol.py
        - prlp/risk
        - prlp/schema.py
        - prlp/timeseries.py
        - prlp/trajectory
      params:
        - seed
        - risk
        - features
        - trajectory.t_pred
        - trajectory.min_obs
        - trajectory.max_obs
      outs:
        - models/${item}/classifier
        - data/metrics/${item}/classifier.json

  # End-to-end evaluation of the future risk-level sequences (Figs. 13-14): scene-grouped folds,
  # the trajectory model and the classifiers (chosen kernels) refitted without the test scenes.
  evaluate:
    foreach: ${datasets}
    do:
      cmd: >-
        prlp risk evaluate data/processed/${item}/features.parquet --dataset ${item}
        --clusters models/${item}/clusters.json --classifiers models/${item}/classifier
        --study data/metrics/${item}/trajectory.json
        --metrics data/metrics/${item}/risk.json --plots-dir plots/risk --params params.yaml
      deps:
        - data/processed/${item}/features.parquet
        - data/metrics/${item}/trajectory.json
        - models/${item}/clusters.json
        - models/${item}/clusters.labels.parquet
        - models/${item}/classifier/classifier_study.json
        - prlp/__init__.py
        - prlp/cli.py
        - prlp/commands
        - prlp/config.py
        - prlp/errors.py
        - prlp/features
        - prlp/history.py
        - prlp/io.py
        - prlp/predictor.py
        - prlp/predictor_config.py
        - prlp/parallel.py
        - prlp/protocol.py
        - prlp/report
        - prlp/risk
        - prlp/schema.py
        - prlp/timeseries.py
        - prlp/trajectory
      params:
        - seed
        - trajectory
        - risk
        - features
      outs:
        - data/metrics/${item}/risk.json
      plots:
        - plots/risk/${item}:
            cache: false

  # The served model: the production LSTM and the classifiers composed into a RiskPredictor
  # (what the registry logs and `prlp predict` runs).
  assemble:
    foreach: ${datasets}
    do:
      cmd: >-
        prlp risk assemble --classifiers models/${item}/classifier
        --trajectory-model models/${item}/trajectory.pt -o models/${item}/predictor
        --params params.yaml
      deps:
        - models/${item}/classifier
        - models/${item}/trajectory.pt
        - prlp/__init__.py
        - prlp/cli.py
        - prlp/commands
        - prlp/config.py
        - prlp/errors.py
        - prlp/features
        - prlp/history.py
        - prlp/io.py
        - prlp/predictor.py
        - prlp/predictor_config.py
        - prlp/parallel.py
        - prlp/protocol.py
        - prlp/risk
        - prlp/schema.py
        - prlp/timeseries.py
        - prlp/trajectory
      params:
        - trajectory
        - features
        - ingest                 # recorded in predictor.json: a served bag is perceived so
      outs:
        - models/${item}/predictor

  # Headline numbers of each dataset (scalars, prlp.metrics.headline): these are the DVC
  # metrics, one table row per dataset in `dvc metrics show`/`diff`. (DVC flattens every leaf of
  # a metrics file into a column and cannot show lists, so the full files would be unreadable.)
  summary:
    foreach: ${datasets}
    do:
      cmd: >-
        prlp pipeline summary ${item} data/metrics -o metrics/summary/${item}.json
        --params params.yaml
      deps:
        - data/metrics/${item}/trajectory.json
        - data/metrics/${item}/clustering.json
        - data/metrics/${item}/classifier.json
        - data/metrics/${item}/risk.json
        - prlp/__init__.py
        - prlp/cli.py
        - prlp/commands
        - prlp/config.py
        - prlp/errors.py
        - prlp/io.py
        - prlp/metrics
        - prlp/paths.py
        - prlp/pipeline/__init__.py
        - prlp/pipeline/merge.py
        - prlp/pipeline/runner.py
        - prlp/pipeline/sources.py
      metrics:
        - metrics/summary/${item}.json:
            cache: false

  # Per-dataset metrics parts → metrics/<step>.json with one top-level key per dataset (the
  # metrics contract the registry's gate reads; git-tracked, `dvc metrics show metrics/risk.json`).
  # It reads the parts of the datasets listed now, in their order, so a dataset removed from
  # params.yaml leaves no stale key behind.
  metrics:
    cmd: >-
      prlp pipeline merge data/metrics -o metrics trajectory clustering classifier risk
      --params params.yaml
    deps:
      - data/metrics
      - prlp/__init__.py
      - prlp/cli.py
      - prlp/commands
      - prlp/config.py
      - prlp/errors.py
      - prlp/io.py
      - prlp/metrics
      - prlp/paths.py
      - prlp/pipeline/__init__.py
      - prlp/pipeline/merge.py
      - prlp/pipeline/runner.py
      - prlp/pipeline/sources.py
    params:
      - datasets
    outs:
      - metrics/trajectory.json:
          cache: false
      - metrics/clustering.json:
          cache: false
      - metrics/classifier.json:
          cache: false
      - metrics/risk.json:
          cache: false
