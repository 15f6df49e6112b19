# The study's parameters.  The groups hold the `default` scale, what `dvc repro` runs;
# `scales:` lists the keys each other scale changes.  Switch: dvc exp run -S scale=smoke
# src/l2g/config.py checks every key: a typo fails at once, naming the key.
scale: default          # smoke (the tests), default, long (10x the training), paper (the thesis')
seed: 0                 # the data, the pretraining and the claims' bootstrap
# each run is trained and evaluated once per seed (e.g. [0, 1, 2]; files <run>_seed<k>)
seeds: [0]

# the objects, a key of `benchmarks`: its files go to data/, models/, reports/<benchmark>/
benchmark: procedural
# per benchmark, the prepare keys it replaces; gpnet: GPNet's gpnet_data/ and YCB (README)
benchmarks:
  procedural: {objects: procedural, shift_objects: procedural}
  gpnet: {objects: data/external/gpnet_data, shift_objects: data/external/ycb_objects, n_train: 196}

prepare:
  n_train: 195            # training objects
  n_test: 30              # test objects
  n_shift: 15             # domain-shift objects (Table 5.2)
  pairs_per_object: 400   # antipodal contact pairs per object, each simulated at 9-18 pitches
  train_views: 10         # depth views per training object
  test_views: 5           # depth views per test and shift object
  density: null           # object density, kg/m^3; null: GPNet's mass, 2 x volume
  workers: 2              # simulation processes
  n_pretrain_shapes: 200  # extra unlabelled pybullet_data shapes for DeCo's pretraining

pretrain:                 # DeCo's self-supervised pretraining
  n_points: 512           # points per shape
  epochs: 6
  batch_size: 16
  lr: 0.001
  views_per_shape: 2      # partial views of each training object taken as unlabelled shapes
  threads: 2              # torch threads
  # true: kNN graphs rebuilt on the features in each block (published); false: one xyz graph
  deco_dynamic_graph: false
  # gpdnet: GPDNet's edge-conditioned convolution (published); mean_edgeconv: a mean EdgeConv
  deco_local_conv: mean_edgeconv

train:
  l2g_runs: [l2g_deco, l2g_deco_variant]      # the L2G configurations `dvc repro` trains
  gpnet_runs: [gpnet_pointnet2, gpnet_deco]   # the GPNet ones
  configurations:         # run name -> method, encoder, DeCo pretrained, L2G's classifier variant
    l2g_deco: {method: l2g, encoder: deco, pretrained: true, classifier_variant: false}
    l2g_deco_variant: {method: l2g, encoder: deco, pretrained: true, classifier_variant: true}
    l2g_deco_scratch: {method: l2g, encoder: deco, pretrained: false, classifier_variant: false}
    l2g_pointnet2: {method: l2g, encoder: pointnet2, pretrained: false, classifier_variant: false}
    gpnet_pointnet2: {method: gpnet, encoder: pointnet2, pretrained: false, classifier_variant: false}
    gpnet_deco: {method: gpnet, encoder: deco, pretrained: true, classifier_variant: false}
  n_points: 1024          # points per view fed to the networks
  epochs: 12              # GPNet's; L2G trains l2g.epochs_factor times as many
  views_per_epoch: 100    # training views drawn per epoch
  lr: 0.001               # Adam's rate (the thesis: 1e-4, the `paper` scale's)
  weight_decay: 0.0001
  lr_halve_every: 3       # epochs (L2G: x l2g.epochs_factor), schedule step only
  schedule: step          # step: halved every lr_halve_every; cosine: warm-up, then cosine decay to lr_final
  warmup: 0.02            # cosine: share of the run's steps the rate rises from ~0 to lr
  lr_final: 0.00001       # cosine: the last step's rate
  val_objects: 16         # training objects held out for the validation curves
  val_views: 2            # views validated per held-out object
  cls_grasps: 1000        # annotated grasps fed to the classifier per view
  cls_positive_ratio: 0.3 # their share of successes
  threads: 2              # torch threads, in all
  processes: 1            # data-parallel training processes (gloo), each with threads / processes threads
  device: auto            # cuda when available, else cpu; the same code runs on both
  temperature_lr: 0.003   # the sampler temperature's own Adam rate, never halved

l2g:
  n_samples: 500          # contact points the sampler generates per view
  project_k: 10           # cloud points each sampled point is soft-projected onto
  neighbourhood: 100      # points around a contact that the regressor and classifier convolve
  w_simp: 10.0            # loss weight of the sampler's simplification
  w_proj: 1.0             # of the projection's temperature
  w_reg: 1.0              # of the regression (centre + w_quat x orientation)
  w_quat: 0.1
  w_cls: 1.0              # of the classifier's BCE
  epochs_factor: 3        # L2G's epochs and lr halvings: this many times train's
  # before_pool: the grasp embedding joins before the pooling conv (the original); after_pool: after its ReLU
  classifier_fusion: before_pool
  init: kaiming           # kaiming: heads kaiming-normal, zero bias (the original); torch: PyTorch's

gpnet:
  grid_size: 10           # anchors: a grid_size^3 grid
  grid_pitch: 0.022       # m
  gate: 0.075             # m: a (contact, anchor) pair closer than this is a proposal
  positive_radius: 0.038  # m: a proposal is positive with its anchor this close to an annotated centre
  max_proposals_train: 2000  # proposals per step (GPNet's 4000, halved, the same 1:1:2 shares)
  w_angle: 0.01           # loss weight of the pitch angle
  optimizer: adam         # adam, or sgd as GPNet's original trains (momentum below, train.lr and weight_decay)
  momentum: 0.9           # sgd only

evaluate:
  views: 5                # views 0..views-1 of every test and shift object
  n_points: 1024          # points per view
  workers: 2              # simulation processes
  figure_objects: 8       # objects drawn in Figure 5.1

# The learning curve (dvc.yaml's train_curve_*, evaluate_curve_* and learning_curve stages):
# the study's runs trained m times longer, m x train.epochs epochs (L2G: x l2g.epochs_factor)
# with the rate halved every m x train.lr_halve_every, each point a variant of the study
# (models/, reports/<benchmark>/variants/x<m>/).  The study's own runs are its m = 1 points,
# so budgets lists m >= 2 only.  DVC builds the stages' matrices from this group as it
# stands (it resolves no scale), so no scale changes it: e.g. dvc exp run -S 'curve.budgets=[3,10]'.
# [] (the default): no extra training; reports/<benchmark>/learning_curve.csv then holds the
# study's runs alone.  tests/test_pipeline.py's smoke repro sets budgets [2] for one run of each method.
curve:
  l2g_runs: [l2g_deco]          # each one of train.l2g_runs
  gpnet_runs: [gpnet_pointnet2] # each one of train.gpnet_runs
  budgets: []                   # multiples m >= 2 of the study's training
  seeds: [0]                    # each one of seeds
  reported: ""                  # "": the report, release and timing present the study's runs; "variants/x<m>/": budget m's

# where every simulation runs (docs/cluster.md); it changes no output, so no stage lists it
simulation:
  backend: local          # local: a pool of prepare / evaluate.workers processes; ray: Ray tasks
  ray_address: null       # the Ray cluster; null: $RAY_ADDRESS, else a local Ray instance

scales:
  smoke:                  # the tests' scale
    prepare: {n_train: 8, n_test: 4, n_shift: 3, pairs_per_object: 12, train_views: 3, test_views: 2, n_pretrain_shapes: 4}
    pretrain: {n_points: 256, epochs: 1, batch_size: 4, views_per_shape: 1}
    train: {n_points: 256, epochs: 12, views_per_epoch: 10, lr: 0.003, val_objects: 2, cls_grasps: 64}
    l2g: {n_samples: 32, neighbourhood: 16, epochs_factor: 2}
    gpnet: {max_proposals_train: 256}
    evaluate: {views: 2, n_points: 256, figure_objects: 2}
  # 10x the training views, the schedule's shape kept: the same runs as the default scale's
  # learning-curve points of budget 10 (curve.budgets: [10]; one configuration, one number)
  long:
    train: {epochs: 120, lr_halve_every: 30}
  paper:                  # the thesis' settings, for a GPU
    prepare: {pairs_per_object: 7500, train_views: 100, test_views: 5, n_pretrain_shapes: 1000}
    pretrain: {n_points: 2048, epochs: 100, batch_size: 32, deco_dynamic_graph: true, deco_local_conv: gpdnet}
    train: {n_points: 4096, epochs: 400, views_per_epoch: 195, lr: 0.0001, lr_halve_every: 100, val_views: 5, temperature_lr: 0.0001}
    gpnet: {max_proposals_train: 4000}
    l2g: {epochs_factor: 1}
    evaluate: {n_points: 4096}
