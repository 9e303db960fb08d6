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
    min_ego_speed_mps: 0.5    # a vehicle track is an ego only if its median speed is at least this (m/s)
    min_covisible_frames: 10  # minimum frames a pedestrian must be in the ego's view (dataset frames)

features:
  fps: 6.5                    # resampling rate of every track (Hz); paper: 6.5
  max_gap_s: 1.0              # split a track where consecutive observations are further apart (s)
  min_track_frames: 10        # drop tracks shorter than this after resampling (frames)
  lowess_window_s: 1.5        # LOWESS window (s) -> fraction per track; smooths at the native rate, then resamples
  lowess_iterations: 0        # LOWESS robustifying iterations (0 = plain local regression)
  causal_window_s: 1.0        # runtime view: past-only local linear fit over this window (s) -> x_c, y_c, vx_c, vy_c, ttc_c
  ttc_cap_s: 10.0             # TTC when not closing, and its upper bound (s); paper: 10
  interaction:                # automatic replacement of the paper's manual car-following removal
    enabled: true             # drop tracks that never interact with the ego vehicle; paper: removed by hand
    max_distance_m: 30.0      # an interacting frame has the pedestrian within this distance (m) ...
    path_half_width_m: 2.0    # ... and in the ego path (x >= 0, |y| <= this, m) ...
    horizon_s: 5.0            # ... now or within this time at its current relative velocity (s)
    min_frames: 2             # keep a track if at least this many of its frames interact

trajectory:
  t_pred: 5                   # prediction horizon of the production model (frames); paper: 5
  t_pred_study: [1, 2, 3, 4, 5, 6, 7, 8]   # horizons of the ADE study (frames); paper: 1..8
  min_obs: 4                  # first prediction after this many observed frames; paper: 4
  max_obs: 12                 # observation window fed to the LSTM (most recent frames); paper: all from frame 1
  hidden_size: 32             # LSTM hidden units; paper: not stated
  num_layers: 1               # stacked LSTM layers; paper: 1
  target: residual_cv         # what the LSTM regresses: absolute (paper) | offset from last point | residual_cv over constant velocity
  extra_inputs: false         # add ego speed and yaw rate to each history row (off = the paper: positions only)
  absolute_position: false    # also feed absolute positions (the paper's input); off = relative positions + steps only (generalises better)
  ensemble: 1                 # networks trained with consecutive seeds and averaged; paper: 1
  mirror: true                # also train on every window mirrored left/right (y and yaw rate negated); paper: no
  validation_share: 0.2       # hold out this share of the training scenes; keep the epoch (0 = untrained = CV) with the lowest held-out loss; 0 = off
  frame: auto                 # vehicle = relative motion as given | ego = ego-motion-compensated frame | auto = whichever CV reference fits the training windows better (ego/auto: the LSTM also reads ego speed and yaw rate)
  epochs: 20                  # training epochs (raised on small data to reach min_steps); paper: not stated
  min_steps: 1500             # minimum gradient steps of a training run (small datasets get more epochs)
  batch_size: 128             # minibatch size (windows)
  learning_rate: 0.003        # Adam learning rate, cosine-decayed to 0 over the run
  weight_decay: 0.0           # Adam weight decay
  folds: 5                    # k-fold cross-validation grouped by group_by (prlp.protocol); paper: 5
  repeats: 3                  # repeats of the k-fold study with reshuffled folds (prlp.protocol); paper: 10
  study_mode: slice           # slice = one T=max network per fold scored at every T, plus in the runtime view the t_pred network (trained as the served one) scored at t_pred | per_horizon = one network per T (paper)
  group_by: scene             # CV groups (prlp.protocol): scene (KITTI sequence; VCI clip x ego, merged when egos share a pedestrian; a bag) | track (paper: trajectories; leaks the scene's ego motion)
  threads: 1                  # torch intra-op threads (results are bit-reproducible for a given value)
  min_windows: 32             # training refuses fewer windows than this (and fewer tracks with a window than folds)

risk:
  folds: 5                    # folds of the end-to-end evaluation (prlp.protocol; SVM CV: classifier.folds)
  repeats: 3                  # repeats of those folds with reshuffled groups; paper: 10
  group_by: scene             # fold groups: scene (KITTI sequence, VCI clip x ego, a bag) | track
  trajectory: served          # trajectory model of the evaluation: served (the ADE study's choice, what the gate must judge) | lstm (fit per fold) | cv (ad hoc: registering a predictor that serves another is refused)
  bootstrap: 200              # bootstrap resamples of test scenes for confidence intervals
  min_states_per_cluster: 5   # clustering/training refuse fewer states than this per level (K x this)
  reference: null             # level definition (or clusters.json) every clustering aligns to, a file under data/reference/ (a dep of the cluster stage); {dataset} is replaced; null = the naming rule
  naming:                     # absolute guards of the level names (prlp.risk.naming; paper section 3.2)
    ttc_low_s: 6.0            # "low TTC": centroid mean TTC at most this (s)
    ttc_high_s: 6.0           # "high TTC": centroid mean TTC at least this (s)
    near_m: 15.0              # "close": centroid range hypot(x, y) at most this; "far" beyond (m)
    fast_closing_mps: 3.0     # "approaching fast": centroid closing speed at least this (m/s)
    slow_longitudinal_mps: 2.0  # "slow longitudinally": centroid |vx| at most this (m/s)
  clustering:
    features: [x, y, vx, vy, ttc]  # state vector S_all; paper: [px, py, vx, vy, TTC]
    mirror_symmetric: false   # cluster/classify the left-right mirror-canonical state (y -> |y|, vy -> sign(y) vy; prlp.risk.symmetry); paper: false; off: measured, it names no missing level on KITTI/DUT/demo
    k: 4                      # number of risk levels; null = choose by the BIC/silhouette rule; paper: 4
    k_min: 2                  # smallest K of the sweep; paper: 2
    k_max: 8                  # largest K of the sweep; paper: 8
    method: auto              # auto: among kpca_kmc, sc, tiered the ones naming all four levels, then silhouette | kpca_kmc | sc | tiered (TTC 2-means, then KPCA-KMC per tier)
    kpca_gamma: null          # RBF kernel width of KPCA; null = 1 / n_features
    kpca_components: 5        # KPCA components kept before KMeans
    sc_neighbors: 10          # kNN graph neighbours of spectral clustering
    exact_max_states: 4000    # above this many states: Nystroem KPCA / sampled spectral + extension
    nystrom_components: 300   # Nystroem landmark count of the approximation
    silhouette_sample: 2000   # states sampled to compute silhouettes (standard error ~0.01)
    min_cluster_share: 0.02   # a partition with a smaller cluster is degenerate (loses method choice)
    stability_resamples: 10   # bootstrap resamples of scenes for the stability ARI (0 = skip)
  classifier:
    kernels: [linear, quadratic, cubic, gaussian]  # SVM kernels compared; paper: the same four
    c: 10.0                   # SVM box constraint C
    folds: 5                  # CV folds of the classifier study, grouped by risk.group_by, risk.repeats times; paper: 5
    max_train_states: 20000   # subsample of states used to fit an SVM
    speed_rows: 100000        # rows used to measure prediction speed (observations/s)
    accuracy_tolerance: 0.005 # best kernel = fastest within this CV-accuracy gap of the most accurate
  operating_point:            # how readily Φ_all says Dangerous/Alert (prlp.risk.operating_point): offsets of
                              #   its one-vs-one vote, chosen on constant-velocity predictions of the training tracks only
    enabled: true             # false = the plain vote (the paper's)
    max_dangerous_miss: 0.04  # target Dangerous miss rate on those predictions (below the gate's 0.05: unseen scenes drift)
    max_alert_miss: 0.12      # target Alert miss rate (below the gate's 0.15)
    max_accuracy_cost: 0.03   # accuracy the offsets may cost against the plain vote on those predictions (share)
    max_false_warning: 0.12   # share of truly safe states the offsets may call Dangerous/Alert there (below the gate's 0.15)

gate:                         # challenger -> champion rule (prlp/registry/gate.py); per dataset
  max_dangerous_error: 0.05   # promote only if the Dangerous miss rate is strictly below this (share)
  max_alert_error: 0.15       # promote only if the Alert miss rate is strictly below this (share)
  max_false_warning: 0.15     # promote only if the share of truly safe states warned of (called Dangerous or Alert) is strictly below this
  min_level_states: 60        # ... and each dataset scored at least this many true Dangerous and true Alert states: with fewer, even no miss would not show a 5 % miss rate ruled out (95 %: 0.95^59 < 0.05)
  error_tolerance: 0.005      # a miss rate may exceed the champion's by at most this; ties promote
  max_accuracy_drop: 0.01     # overall accuracy may fall below the champion's by at most this
  min_accuracy: 0.5           # absolute floor: promote only if overall accuracy >= this on every dataset

ingest:
  sensors: data/sensors.yaml  # the sensors file mapping roles to topics
  detector: auto              # auto | lidar | hog | onnx | topic | fusion. auto: LiDAR clusters
                              #   (fused with the recorded detections topic when present); camera-only
                              #   (topic, else onnx_model, else HOG) when a bag has no LiDAR.
                              #   hog|onnx|topic|fusion: that 2D detector fused with LiDAR; fusion =
                              #   topic if recorded, else onnx if onnx_model is set, else HOG
  onnx_model: null            # path of a YOLO-style ONNX detector file (used by onnx/fusion); never downloaded
  max_range_m: 25.0           # pedestrians farther than this from the vehicle are ignored (m)
  sync_tolerance_s: 0.05      # bag reading: max header-time gap sweep <-> paired image/detections (s)
  ego_max_gap_s: 0.5          # bag reading: frames this far outside the odometry span get no ego state (s)
  max_coordinate_m: 1000.0    # integrity: a LiDAR point beyond this on any axis (sensor frame) marks a corrupt bag (m)
  lock_timeout_s: 600.0       # `prlp ingest` / ingest flow: wait at most this long for another ingest of the store (s)
  lidar:
    min_range_m: 1.0          # drop returns closer than this to the LiDAR (ego body) (m)
    ground_cell_m: 1.0        # ground grid cell: lowest point per cell is the ground (m)
    ground_max_step_m: 0.3    # a cell's lowest point this far from its 5x5 neighbours' median is not ground (m)
    ground_plane_tolerance_m: 0.5 # the ground is at most this above a robust plane through the cell grounds (m)
    min_height_m: 0.2         # obstacle points start this high above the local ground (m)
    max_height_m: 3.0         # obstacle points end this high above the local ground (m)
    cluster_cell_m: 0.15      # smallest bird's-eye-view grid cell of connected-component clustering (m)
    cluster_spacings: 1.5     # cell = this many azimuth steps of the scan (measured) at cluster_ref_range_m,
    cluster_ref_range_m: 20.0 #   clipped to cluster_cell_m..2*cluster_cell_m (follows the sensor's resolution)
    ped_min_height_m: 1.0     # a pedestrian cluster's top is at least this high (m)
    ped_max_height_m: 2.1     # ... and at most this high above the ground (m)
    ped_max_cut_top_m: 1.95   # a cluster reaching the highest beam (cut by the field of view) is at least this tall: not a pedestrian (m)
    ped_max_bottom_m: 0.8     # ... its lowest point at most this high (m)
    ped_min_vertical_extent_m: 0.5 # ... and its points span at least this height (m)
    ped_max_depth_std_m: 0.2  # max std of the points along the viewing ray (a body's visible surface is shallow) (m)
    ped_min_thickness_m: 0.03 # min std along the thinnest horizontal direction (a body is curved, a wall face flat) (m)
    ped_flat_test_width_m: 0.45 # ... tested only on clusters this wide (a narrow slice of a body is flat too) (m)
    ped_min_width_m: 0.25     # min width across the viewing ray, sqrt(12)*std (rejects poles, grazing wall slices) (m)
    ped_max_width_m: 0.9      # max width across the viewing ray (rejects car backs; two people side by side too) (m)
    ped_max_footprint_m: 1.2  # largest x or y extent of a pedestrian cluster (m)
    min_points_at_10m: 20.0   # rules decision: minimum points of a pedestrian at 10 m, scaled by (10/r)^2, floor 3
    decision: model           # model: the fitted JSON classifier decides pedestrian vs other; rules: the ped_* limits above
    classifier: null          # pedestrian classifier JSON (null = prlp/perception/models/pedestrian_classifier.json)
    partial_threshold: 0.15   # clusters below the model's threshold but at least this probable wait for a camera box
    min_cluster_points: 4     # fewest LiDAR points of a pedestrian candidate
    split_width_m: 0.8        # a component wider than this across the ray is split into people (k-means; 0 = never)
    split_max_footprint_m: 1.6 # ... or with a footprint over ped_max_footprint_m, up to this (groups of 2-3)
    split_person_m: 0.55      # ... into round(size / this) people, 2-4
    split_dip_m: 0.2          # ... kept only where the height profile dips this much between neighbours (heads)
    surface_correction: true  # shift the centroid of the visible surface back to the body centre
    body_radius_m: [0.1, 0.35] # clip range of the body half-width estimated from the points' spread (m)
    body_depth_ratio: 0.65    # body half-depth / half-width (people ~0.6-0.7; a round cylinder 1.0)
  camera:
    min_score: 0.3            # minimum 2D detection score (HOG SVM margin / ONNX confidence)
    nms_iou: 0.5              # non-maximum suppression IoU of 2D boxes
    hog_scale: 1.05           # HOG detectMultiScale pyramid scale factor
    hog_min_image_height: 720 # HOG upscales smaller images to at least this height (px)
    hog_stride: 8             # HOG window stride (px); 4 finds more at 4x the time
    hog_hit_threshold: 0.0    # HOG SVM margin of a window hit before grouping (OpenCV default 0)
    onnx_input_size: 640      # square input of the ONNX detector when its input shape is dynamic (px)
    onnx_person_class: 0      # class index of "person" in the ONNX detector's output (COCO: 0)
    ground_z_m: 0.0           # ground height in the base frame for camera-only depth (m)
    min_box_points: 3         # LiDAR points inside a box needed to fuse it with LiDAR depth
    confirm_above: 0.9        # with a 2D source: LiDAR candidates the camera sees without a box are not confirmed below this probability: they continue a track, never start one (>1: always confirmed)
  tracker:
    gate_m: 1.5               # association gate: max distance prediction-detection (m)
    min_hits: 3               # detections before a track is confirmed (its first rows are kept)
    max_misses: 5             # missed frames before a track ends (0.5 s at 10 Hz: bridges short occlusions)
    process_noise: 1.0        # constant-velocity Kalman process noise, acceleration std (m/s^2)
    measurement_noise_m: 0.1  # position measurement noise std (m)
    initial_speed_sigma: 2.0  # velocity std of a new track (m/s)
    fill_gaps: true           # fill gaps of <= max_misses frames a track survives with predictions (source "coasted")
    weak_gate_m: 1.0          # a partial LiDAR cluster this close to an unmatched confirmed track's prediction continues it (source "partial"; never starts a track; 0 = off) (m)

orchestration:
  task_runner: threads        # threads | dask | ray | sequential (env PRLP_TASK_RUNNER overrides)
  max_workers: 2              # concurrent bag workers (threads, or local Dask worker processes)
  dask_address: null          # scheduler of an existing Dask cluster, tcp://host:8786 (env PRLP_DASK_ADDRESS); null = local cluster
  dask_processes: true        # local Dask cluster: one process per worker (true) or threads (false)
  ray_address: null           # address of an existing Ray cluster, ray://host:10001 (env PRLP_RAY_ADDRESS); null = local Ray
  landing: data/landing       # drop zone the ingest flow scans for new bags
  raw: data/raw               # ingested bags are moved here (DVC-tracked)
  quarantine: data/quarantine # bags that failed to ingest, each with <name>.error.json
  store: data/interim         # tracks partitions tracks/<bag hex>.parquet + manifest.parquet; fixed: the bags source reads it here
  dvc_add: true               # version the ingested data with `dvc add` (warns and continues outside a DVC repo)
  dvc_push: true              # push the data version to the DVC remote after an ingest
  dvc_remote: .prlp/dvc-remote  # folder made the default remote (.dvc/config.local) when the repo has none; null = warn
  git_commit: false           # commit the .dvc files to git after an ingest
  cron: "0 2 * * *"           # nightly schedule of `prlp deploy serve` / `prlp deploy apply`
  timezone: UTC               # timezone of the cron schedule
  work_pool: prlp-process     # Prefect work pool of `prlp deploy apply` (process type)
  retrain_limit: prlp-retrain # Prefect global concurrency limit (1 slot) held while retraining
  register_dataset: null      # whose models/<ds>/predictor the retrain registers (null = first of datasets)
  lock_timeout_s: 3600.0      # wait at most this long for a running retrain to finish (s)
  retries: 2                  # retries of a task on a transient error (I/O, network), not on a corrupt bag
  retry_delay_s: 2.0          # delay between retries (s)

mlflow:
  experiment: prlp            # MLflow experiment name
  tracking_uri: null          # null = $MLFLOW_TRACKING_URI or sqlite:///.prlp/mlflow.db
  retries: 3                  # retries when the tracking server is unreachable
  backoff_s: 1.0              # first retry delay, doubled each time (s)
  lock_timeout_s: 120.0       # how long a promotion waits for the registry gate lock (s)
  lock_ttl_s: 300.0           # a gate lock older than this is stale and taken over (s)
  request_timeout_s: 10.0     # one HTTP request to the tracking server waits at most this for an answer (s)
  probe_timeout_s: 5.0        # a server that accepts connections but answers /health slower than this is down (s)
