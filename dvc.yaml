# PRLP pipeline (DVC 3). `dvc repro` runs it; `dvc exp run -S trajectory.epochs=10` tries a change.
#
# Every step runs once per dataset of `datasets` in params.yaml (foreach), writing per-dataset
# outputs (DVC forbids two stages writing one file); the last stage merges the per-dataset
# metrics into metrics/<step>.json, one top-level key per dataset. Layout:
#   data/external/<ds>        link to the dataset's source folder (public data or data/raw)
#   data/interim/<ds>/        tracks.parquet (+ the ingest manifest for bags)
#   data/processed/<ds>/      features.parquet
#   data/metrics/<ds>/        per-dataset metrics parts (<step>.json, key = <ds>)
#   models/<ds>/              trajectory.pt, clusters.json (+ labels), classifier/, predictor/
#   metrics/<step>.json       merged metrics, one key per dataset (git-tracked)
#   metrics/summary/<ds>.json headline scalars: the DVC metrics (`dvc metrics show/diff`)
#   plots/                    plot data and figures (git-tracked), `dvc plots show --json`
#
# Commands run with the first `python`/`prlp` on PATH: activate the venv (`. .venv/bin/activate`)
# or use `make repro`, `prlp.dvcutil.run_dvc` or the flows, which put .venv/bin first on PATH.
# Every command loads and validates the WHOLE params.yaml, so a bad key stops the first stage.
# Code deps: each stage depends on its own package (prlp/features, prlp/trajectory, ...), so a
# code change reruns it; shared modules (prlp/config.py, io.py, schema.py) are not deps (every
# helper edits them): after changing one, run `dvc repro -f`.

stages:
  # Validate params.yaml and link data/external/<ds> to the dataset's source: the public data
  # under $PRLP_SHARED_DATA (default ../shared/data), the bags under data/raw (`dvc add data/raw`).
  # DVC cannot read environment variables, so this cheap stage runs every time; its marker
  # output never changes, so nothing downstream reruns unless the data behind the link changed.
  sources:
    foreach: ${datasets}
    do:
      cmd: python -m prlp.dvcutil --params params.yaml sources ${item} -o data/external/${item}.json
      always_changed: true
      deps:
        - prlp/dvcutil.py
      params:
        - datasets
      outs:
        - data/external/${item}.json:
            cache: false

  # Source → tracks table (vehicle frame): `prlp import kitti`, `prlp import vci --dataset <ds>`
  # or `prlp ingest` for bags (see prlp.dvcutil.import_command). The stage declares the params of
  # every adapter (one foreach body serves all datasets); a change reruns the cheap imports, and
  # the downstream stages only if a tracks table actually changed.
  import:
    foreach: ${datasets}
    do:
      cmd: python -m prlp.dvcutil --params params.yaml import ${item} -o data/interim/${item}
      deps:
        - data/external/${item}.json
        - data/external/${item}
        - prlp/dvcutil.py
        - prlp/datasets
        - prlp/bags
        - prlp/perception
      params:
        - import
        - ingest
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
        - prlp/features
      params:
        - features
      outs:
        - data/processed/${item}/features.parquet

  # The production LSTM trajectory predictor (paper section 2.2), trained on every window.
  train_lstm:
    foreach: ${datasets}
    do:
      cmd: >-
        prlp trajectory train data/processed/${item}/features.parquet
        -o models/${item}/trajectory.pt --params params.yaml
      deps:
        - data/processed/${item}/features.parquet
        - prlp/trajectory
      params:
        - seed
        # the whole section: the model file records it (study keys included, see H8-requests)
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
        - prlp/risk
        - prlp/report/risk_plots.py
      params:
        - seed
        - risk.clustering
      outs:
        - models/${item}/clusters.json
        - models/${item}/clusters.labels.parquet
        - data/metrics/${item}/clustering.json
      plots:
        - plots/clustering/${item}:
            cache: false

  # Kernel-SVM classifiers Φ_all and Φ_ttc (Tables II/III): CV accuracy and speed per kernel,
  # the chosen kernels saved with skops.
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
        - prlp/risk
      params:
        - seed
        - risk.classifier
      outs:
        - models/${item}/classifier
        - data/metrics/${item}/classifier.json

  # End-to-end evaluation of the future risk-level sequences (Figs. 13-14): track-grouped folds,
  # the trajectory model and the classifiers (chosen kernels) refitted without the test tracks.
  evaluate:
    foreach: ${datasets}
    do:
      cmd: >-
        prlp risk evaluate data/processed/${item}/features.parquet --dataset ${item}
        --clusters models/${item}/clusters.json --classifiers models/${item}/classifier
        --metrics data/metrics/${item}/risk.json --plots-dir plots/risk --params params.yaml
      deps:
        - data/processed/${item}/features.parquet
        - models/${item}/clusters.labels.parquet
        - models/${item}/classifier/classifier_study.json
        - prlp/risk
        - prlp/trajectory
        - prlp/predictor.py
        - prlp/report/risk_plots.py
      params:
        - seed
        - trajectory
        - risk.folds
        - risk.trajectory
        - risk.classifier
        - features.ttc_cap_s
      outs:
        - data/metrics/${item}/risk.json
      plots:
        - plots/risk/${item}:
            cache: false

  # The served model: the production LSTM and the classifiers composed into a RiskPredictor
  # (what the registry logs and `prlp risk predict` runs).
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
        - prlp/predictor.py
      params:
        - trajectory.min_obs
        - trajectory.max_obs
        - features.ttc_cap_s
      outs:
        - models/${item}/predictor

  # Headline numbers of each dataset (scalars): these are the DVC metrics, one table row per
  # dataset in `dvc metrics show`/`diff`. (DVC flattens every leaf of a metrics file into a
  # column and cannot show lists, so the full files below would be unreadable there.)
  summary:
    foreach: ${datasets}
    do:
      cmd: >-
        python -m prlp.dvcutil --params params.yaml summary ${item} data/metrics
        -o metrics/summary/${item}.json
      deps:
        - data/metrics/${item}/trajectory.json
        - data/metrics/${item}/clustering.json
        - data/metrics/${item}/classifier.json
        - data/metrics/${item}/risk.json
        - prlp/dvcutil.py
      metrics:
        - metrics/summary/${item}.json:
            cache: false

  # Per-dataset metrics parts → metrics/<step>.json with one top-level key per dataset (the
  # metrics contract the registry's gate reads; git-tracked, `dvc metrics show metrics/risk.json`).
  # It reads the parts of the datasets listed now, in their order, so a dataset removed from
  # params.yaml leaves no stale key behind.
  metrics:
    cmd: >-
      python -m prlp.dvcutil --params params.yaml merge data/metrics -o metrics
      trajectory clustering classifier risk
    deps:
      - data/metrics
      - prlp/dvcutil.py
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
