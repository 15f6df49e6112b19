# Parameters of the study.  The groups below are the `default` scale (what `dvc repro`
# runs: the whole study on a 2-core CPU, 78-95 min; stage times in the README);
# `scales:` lists what the `smoke` (tests, seconds), `long` (10x the training, the
# learning curve's 10x point: hours per run on a CPU) and `paper` (the thesis' scale, for
# a GPU) scales change.
# Switch scale in one line:   dvc exp run -S scale=smoke     (or edit `scale:` below)
# Every key is checked by src/l2g/config.py: a typo fails at once, naming the key.
scale: default
# seed: the data, the pretraining and the claims' bootstrap.  seeds: each run is trained
# and evaluated once per seed (e.g. [0, 1, 2]; its files are <run>_seed<k>).
seed: 0
seeds: [0]

# The objects: one entry of `benchmarks` (its prepare keys replace those below); its data,
# models and reports go to data/<name>/, models/<name>/, reports/<name>/, so benchmarks
# live side by side.  procedural: generated, no download.  gpnet: the thesis' benchmark,
# GPNet's 226 objects (GPNet-simulator's gpnet_data/: urdf/, processed/, train_set.csv,
# test_set.csv) and 15 YCB objects (pybullet-object-models' ycb_objects/) for the shift
# set; see the README for where to get them.  Your own: add an entry, or
#   dvc exp run -S benchmark=gpnet -S benchmarks.gpnet.objects=/path/to/gpnet_data
benchmark: procedural
benchmarks:
  procedural: {objects: procedural, shift_objects: procedural}
  gpnet: {objects: data/external/gpnet_data, shift_objects: data/external/ycb_objects, n_train: 196}

prepare:
  n_train: 195
  n_test: 30
  n_shift: 15
  # antipodal pairs x 9-18 pitches: ~5.4k annotated candidates per object (paper: ~100k, GPNet's)
  pairs_per_object: 400
  train_views: 10
  test_views: 5
  density: null
  workers: 2
  n_pretrain_shapes: 200

pretrain:
  # ~0.06 s per 512-point shape per step here (0.16 s at 1024): 6 epochs of ~800 shapes
  # fit the 6-minute budget.  The grasping networks then see 1024 points.
  n_points: 512
  epochs: 6
  batch_size: 16
  lr: 0.001
  views_per_shape: 2
  threads: 2
  # DeCo's published graphs are rebuilt on features in each block (~100 ms per 2048-point
  # cloud here); false reuses one xyz kNN graph (~36 ms): the CPU profile.  Also applies
  # to DeCo trained from scratch.
  deco_dynamic_graph: false
  # DeCo's local convolution. gpdnet: GPDNet's edge-conditioned rank-11 convolution (kNN-8,
  # edge weights exp(-d^2/10), self loop, / 9), DeCo as published (the paper scale's);
  # mean_edgeconv: a mean-aggregated EdgeConv, the default scale's: on GPNet's objects at
  # this scale (one seed) gpdnet trained to the same losses with 15 points less simulation
  # success at top 10 %, at 2x the training and 3.6x the pretraining time (docs/findings.md,
  # learning curve). One encoder forward+backward, 1024 points, 1 thread (CPU time, two runs,
  # under nice on a busy 2-core machine: compare the ratios): xyz graphs 0.15-0.17 s
  # mean_edgeconv vs 0.72-0.96 s gpdnet (5-6x), dynamic graphs 0.20-0.26 s vs 0.74-1.05 s
  # (~4x); 1.49 M vs 1.94 M encoder parameters (local convolutions 118 k vs 570 k).
  deco_local_conv: mean_edgeconv

train:
  l2g_runs: [l2g_deco, l2g_deco_variant]
  gpnet_runs: [gpnet_pointnet2, gpnet_deco]
  configurations:
    l2g_deco: {method: l2g, encoder: deco, pretrained: true, classifier_variant: false}
    l2g_deco_variant: {method: l2g, encoder: deco, pretrained: true, classifier_variant: true}
    l2g_deco_scratch: {method: l2g, encoder: deco, pretrained: false, classifier_variant: false}
    l2g_pointnet2: {method: l2g, encoder: pointnet2, pretrained: false, classifier_variant: false}
    gpnet_pointnet2: {method: gpnet, encoder: pointnet2, pretrained: false, classifier_variant: false}
    gpnet_deco: {method: gpnet, encoder: deco, pretrained: true, classifier_variant: false}
  n_points: 1024
  # The thesis: Adam 1e-4, 400-500 epochs of all shapes, lr halved every 100 (the `paper`
  # scale).  Measured step cost here (python benchmarks/training.py --data <bench>;
  # 1024 points, 2 threads): L2G-DeCo ~0.23-0.26 s (faithful w_avg convs and heads),
  # GPNet ~0.50 s at 2000 proposals (0.42 s at 1000, 0.60 s at 4000).  GPNet: 12 x 100 =
  # 1200 steps, ~11 min per run; L2G: l2g.epochs_factor x that (3600 steps, ~17 min), plus
  # 12 validations per run (every epochs_factor epochs; ~3 s L2G, ~8 s GPNet each): ~57 min
  # for the four runs.  A 10x learning rate
  # halved every quarter of the run (the last fifth runs at 1/8 of it); the sampler
  # temperature on its own clock (temperature_lr, never halved): sigma reaches its floor
  # (0.01) after ~300-600 steps, well before the last fifth (the original: epoch ~60 of 500).
  # bf16 autocast (this CPU has AMX) was measured and not adopted: 1.45x on an L2G step
  # with every matrix product in bf16, 1.1-1.15x when only the feature products are
  # (coordinates in bf16 lose the millimetres the contacts need).
  epochs: 12
  views_per_epoch: 100
  lr: 0.001
  weight_decay: 0.0001
  lr_halve_every: 3
  val_objects: 16
  val_views: 2
  cls_grasps: 1000
  cls_positive_ratio: 0.3
  threads: 2
  device: auto          # cuda when available, else cpu; the same code runs on both
  temperature_lr: 0.003 # the sampler temperature's own Adam rate (its own clock, see above)

l2g:
  n_samples: 500
  project_k: 10
  neighbourhood: 100
  w_simp: 10.0
  w_proj: 1.0
  w_reg: 1.0
  w_quat: 0.1
  w_cls: 1.0
  # L2G's epochs = epochs_factor x train.epochs, halving every epochs_factor x
  # train.lr_halve_every (an L2G step is ~0.25 s here, a GPNet step ~0.5 s): 36 epochs,
  # ~17 min per L2G run.  With 12 its classifier BCE was still falling fast, with 24 it
  # still fell 5 % over the last fifth.
  epochs_factor: 3
  # As the original (antoalli/L2G) builds it: the classifier's grasp embedding is added to
  # each neighbour feature before the pooling convolution and its ReLU (before_pool), and
  # the regressor and classifier layers start kaiming-normal with zero bias (kaiming).
  # after_pool / torch (PyTorch's default init) are the ablations (docs/findings.md).
  classifier_fusion: before_pool
  init: kaiming

gpnet:
  grid_size: 10
  grid_pitch: 0.022
  gate: 0.075
  positive_radius: 0.038
  # proposals per step: GPNet's 4000 (1000 successful, 1000 failed, 2000 negatives)
  # halved for the CPU, same proportions (the `paper` scale: 4000)
  max_proposals_train: 2000
  w_angle: 0.01

evaluate:
  views: 5
  n_points: 1024
  workers: 2
  figure_objects: 8

# Where every simulation runs: prepare's annotation, the evaluations and GPNet's no-NMS
# control (src/l2g/sim/backend.py).  local: this machine, a pool of prepare.workers /
# evaluate.workers processes.  ray: Ray tasks on the cluster at ray_address, else at
# $RAY_ADDRESS, else on a local Ray instance of that many CPUs (docs/cluster.md).
# The backend changes no byte of any output (tests/test_sim_ray.py checks it), so this
# group is in no stage's `params:` in dvc.yaml: switching it reruns nothing, and the
# committed dvc.lock stays valid.  dvc exp run -S simulation.backend=ray
simulation:
  backend: local
  ray_address: null

scales:
  smoke:
    prepare: {n_train: 8, n_test: 4, n_shift: 3, pairs_per_object: 12, train_views: 3, test_views: 2, n_pretrain_shapes: 4}
    pretrain: {n_points: 256, epochs: 1, batch_size: 4, views_per_shape: 1}
    train: {n_points: 256, epochs: 12, views_per_epoch: 10, lr: 0.003, val_objects: 2, cls_grasps: 64}
    l2g: {n_samples: 32, neighbourhood: 16, epochs_factor: 2}
    gpnet: {max_proposals_train: 256}
    evaluate: {views: 2, n_points: 256, figure_objects: 2}
  # 10x the default's training views and the same schedule shape (the lr halved each
  # quarter), the default's data: `python -m l2g.learning_curve --budgets 10` trains the
  # same runs (tests/test_learning_curve.py checks it).  On GPNet's objects its L2G-DeCo reached
  # 85.9 / 75.1 % simulation success at top 10 / 100 % (two seeds; the thesis: 91.0 / 79.4), its
  # GPNet-PointNet++ 70.0 / 53.5 (90.0 / 58.8; two seeds; docs/findings.md, learning
  # curve).  Measured per run, AMD EPYC, 2 cores: L2G-DeCo 132-138 min of training (360
  # epochs, 36,000 views); GPNet-PointNet++ 115-148 min (120 epochs, 12,000 views; ~2.8 h
  # with its validations); the whole study on GPNet's objects: about 11-12 h (an
  # estimate from those runs).
  long:
    train: {epochs: 120, lr_halve_every: 30}
  paper:
    prepare: {pairs_per_object: 7500, train_views: 100, test_views: 5, n_pretrain_shapes: 1000}
    pretrain: {n_points: 2048, epochs: 100, batch_size: 32, deco_dynamic_graph: true, deco_local_conv: gpdnet}
    train: {n_points: 4096, epochs: 400, views_per_epoch: 195, lr: 0.0001, lr_halve_every: 100, val_views: 5, temperature_lr: 0.0001}
    gpnet: {max_proposals_train: 4000}
    l2g: {epochs_factor: 1}
    evaluate: {n_points: 4096}
