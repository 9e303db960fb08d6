# PRLP parameters: one section per stage. Every key is validated (prlp/config.py): an unknown or
# mistyped key stops the first stage with an error naming it. "paper:" gives the paper's value.

seed: 42                      # global random seed (numpy, torch, scikit-learn); paper: n/a
datasets: [kitti, vci-dut]    # datasets the pipeline runs on (kitti = City, vci-dut = Campus)

import:
  kitti:
    max_range_m: 50.0         # drop labelled pedestrians farther than this from the vehicle (m)
  vci:
    rear_axle_offset_m: 1.0   # rear axle behind the vehicle's tracked centre, along heading (m)
    fov_x_min_m: 0.0          # frontal field of view: min forward distance (m); mimics on-board sensors
    fov_x_max_m: 30.0         # frontal field of view: max forward distance (m)
    fov_y_abs_m: 15.0         # frontal field of view: max lateral distance either side (m)
    min_ego_speed_mps: 0.5    # a vehicle serves as ego only while moving at least this fast (m/s)
    min_covisible_frames: 10  # minimum frames a pedestrian must be in the ego's view (dataset frames)

features:
  fps: 6.5                    # resampling rate of every track (Hz); paper: 6.5
  max_gap_s: 1.0              # split a track where consecutive observations are further apart (s)
  min_track_frames: 10        # drop tracks shorter than this after resampling (frames)
  lowess_window_s: 1.5        # LOWESS smoothing window (s), converted to a fraction per track
  lowess_iterations: 0        # LOWESS robustifying iterations (0 = plain local regression)
  ttc_cap_s: 10.0             # TTC when not closing, and its upper bound (s); paper: 10
  interaction:                # automatic replacement of the paper's manual car-following removal
    enabled: true             # drop tracks with no interaction with the ego vehicle
    max_distance_m: 30.0      # interaction needs the pedestrian within this distance (m) ...
    max_ttc_s: 10.0           # ... and TTC below this (s) ...
    lateral_m: 5.0            # ... or within this lateral distance of the ego path (m)

trajectory:
  t_pred: 5                   # prediction horizon of the production model (frames); paper: 5
  t_pred_study: [1, 2, 3, 4, 5, 6, 7, 8]   # horizons of the ADE study (frames); paper: 1..8
  min_obs: 4                  # first prediction after this many observed frames; paper: 4
  max_obs: 12                 # observation window fed to the LSTM (most recent frames)
  hidden_size: 64             # LSTM hidden units
  num_layers: 1               # stacked LSTM layers; paper: 1
  target: residual_cv         # what the LSTM regresses: absolute | offset | residual_cv
  extra_inputs: false         # add velocity and ego speed/yaw rate inputs (off = the paper)
  epochs: 30                  # training epochs
  batch_size: 256             # minibatch size (windows)
  learning_rate: 0.003        # Adam learning rate
  weight_decay: 0.0           # Adam weight decay
  folds: 5                    # k-fold cross-validation grouped by track
  repeats: 1                  # repeats of the k-fold study with different fold seeds
  threads: 1                  # torch intra-op threads (1 keeps results bit-reproducible)

risk:
  folds: 5                    # folds of the end-to-end risk evaluation (grouped by track)
  clustering:
    features: [x, y, vx, vy, ttc]  # state vector S_all; paper: [px, py, vx, vy, TTC]
    k: 4                      # number of risk levels; null = choose by the BIC/silhouette rule; paper: 4
    k_min: 2                  # smallest K of the sweep; paper: 2
    k_max: 8                  # largest K of the sweep; paper: 8
    method: auto              # auto (BIC then silhouette) | kpca_kmc | sc
    kpca_gamma: null          # RBF kernel width of KPCA; null = 1 / n_features
    kpca_components: 5        # KPCA components kept before KMeans
    sc_neighbors: 10          # kNN graph neighbours of spectral clustering
    exact_max_states: 4000    # above this many states use the Nystroem approximation
    nystrom_components: 300   # Nystroem landmark count of the approximation
    silhouette_sample: 4000   # states sampled to compute silhouettes
  classifier:
    kernels: [linear, quadratic, cubic, gaussian]  # SVM kernels compared; paper: the same four
    c: 10.0                   # SVM box constraint C
    folds: 5                  # cross-validation folds of the classifier study; paper: 5
    max_train_states: 20000   # subsample of states used to fit an SVM
    speed_rows: 100000        # rows used to measure prediction speed (observations/s)

gate:
  max_dangerous_error: 0.05   # promote only if the Dangerous miss rate is below this
  max_alert_error: 0.15       # promote only if the Alert miss rate is below this
  error_tolerance: 0.005      # allowed worsening of a miss rate against the champion
  max_accuracy_drop: 0.01     # allowed drop of overall accuracy against the champion

ingest:
  sensors: data/sensors.yaml  # the sensors file mapping roles to topics
  detector: lidar             # lidar | hog | onnx | topic | fusion
  onnx_model: null            # path of an ONNX detector when detector = onnx
  max_range_m: 25.0           # pedestrians farther than this are ignored (m)
  tracker:
    gate_m: 1.5               # association gate (m)
    min_hits: 3               # detections before a track is confirmed
    max_misses: 3             # missed frames before a track ends
    process_noise: 1.0        # constant-velocity Kalman process noise (m/s^2)
    measurement_noise_m: 0.1  # position measurement noise (m)

orchestration:
  task_runner: threads        # threads | dask | ray | sequential
  max_workers: 2              # concurrent bag workers
  dask_address: null          # scheduler address of an existing Dask cluster (null = local)
  cron: "0 2 * * *"           # nightly schedule of `prlp deploy serve`
  timezone: UTC               # timezone of the cron schedule
  retries: 2                  # retries of a task on a transient error
  retry_delay_s: 2.0          # delay between retries (s)

mlflow:
  experiment: prlp            # MLflow experiment name
  tracking_uri: null          # null = $MLFLOW_TRACKING_URI or sqlite:///.prlp/mlflow.db
  retries: 3                  # retries when the tracking server is unreachable
  backoff_s: 1.0              # first retry delay, doubled each time (s)
