# The study.  Each stage runs one notebook (papermill) over the src/l2g library; the
# executed notebooks are rendered to reports/<benchmark>/notebooks/*.html, which share that
# folder's style.css (each stage writes the same file, so it is no stage's output) and
# link a figure the stage wrote under reports/<benchmark>/ instead of embedding it
# (src/l2g/pipeline.py).  Every path is under the benchmark's name (params.yaml
# `benchmark:`; the layout: src/l2g/study.py), every trained or evaluated file under
# <run>_seed<k> (one per seed of `seeds:`).
stages:
  prepare:
    cmd: python -m l2g.pipeline notebooks/01_data_preparation.ipynb 01_data_preparation --out reports/${benchmark}/notebooks
    deps:
      - notebooks/01_data_preparation.ipynb
      - src/l2g/geometry.py
      - src/l2g/objects
      - src/l2g/sim
      - src/l2g/data/annotation.py
      - src/l2g/data/views.py
      - src/l2g/data/layout.py
      - src/l2g/data/prepare.py
    params:
      - scale
      - seed
      - benchmark
      - benchmarks.${benchmark}
      - prepare
      - scales.smoke.prepare
      - scales.paper.prepare
    outs:
      - data/${benchmark}/benchmark
      - data/${benchmark}/pretrain_shapes.npz
      - reports/${benchmark}/data:
          cache: false
      - reports/${benchmark}/notebooks/01_data_preparation.html:
          cache: false

  pretrain_deco:
    cmd: python -m l2g.pipeline notebooks/02_deco_pretraining.ipynb 02_deco_pretraining --out reports/${benchmark}/notebooks
    deps:
      - notebooks/02_deco_pretraining.ipynb
      - src/l2g/models/ops.py
      - src/l2g/models/encoders.py
      - src/l2g/models/deco_pretrain.py
      - src/l2g/pretraining.py
      - src/l2g/models/checkpoint.py
      - data/${benchmark}/benchmark
      - data/${benchmark}/pretrain_shapes.npz
    params:
      - scale
      - seed
      - benchmark
      - pretrain
      - scales.smoke.pretrain
      - scales.paper.pretrain
    outs:
      - models/${benchmark}/deco_pretrained.pt
      - reports/${benchmark}/notebooks/02_deco_pretraining.html:
          cache: false
      - reports/${benchmark}/pretrain_metrics.json:
          cache: false

  train_l2g:
    matrix:
      run: ${train.l2g_runs}
      seed: ${seeds}
    cmd: >-
      python -m l2g.pipeline notebooks/03_l2g_training.ipynb 03_l2g_training_${item.run}_seed${item.seed}
      --out reports/${benchmark}/notebooks -p run ${item.run} -p seed ${item.seed}
    deps: &train_l2g_deps
      - notebooks/03_l2g_training.ipynb
      - src/l2g/models
      - src/l2g/train.py
      - src/l2g/data/dataset.py
      - src/l2g/data/views.py
      - data/${benchmark}/benchmark
      - models/${benchmark}/deco_pretrained.pt
    params: &train_l2g_params
      - scale
      - benchmark
      - train.configurations.${item.run}
      - train.n_points
      - train.epochs
      - train.views_per_epoch
      - train.lr
      - train.weight_decay
      - train.lr_halve_every
      - train.schedule
      - train.warmup
      - train.lr_final
      - train.val_objects
      - train.val_views
      - train.threads
      - train.processes
      - train.device
      - train.temperature_lr
      - train.cls_grasps
      - train.cls_positive_ratio
      - pretrain.deco_dynamic_graph
      - pretrain.deco_local_conv
      - l2g
      - scales.smoke.train
      - scales.smoke.l2g
      - scales.long.train
      - scales.paper.train
      - scales.paper.l2g
    outs:
      - models/${benchmark}/${item.run}_seed${item.seed}.pt
      - reports/${benchmark}/train/l2g/${item.run}_seed${item.seed}.csv:
          cache: false
      - reports/${benchmark}/notebooks/03_l2g_training_${item.run}_seed${item.seed}.html:
          cache: false

  train_gpnet:
    matrix:
      run: ${train.gpnet_runs}
      seed: ${seeds}
    cmd: >-
      python -m l2g.pipeline notebooks/04_gpnet_training.ipynb 04_gpnet_training_${item.run}_seed${item.seed}
      --out reports/${benchmark}/notebooks -p run ${item.run} -p seed ${item.seed}
    deps: &train_gpnet_deps
      - notebooks/04_gpnet_training.ipynb
      - src/l2g/models
      - src/l2g/train.py
      - src/l2g/data/dataset.py
      - src/l2g/data/views.py
      - data/${benchmark}/benchmark
      - models/${benchmark}/deco_pretrained.pt
    params: &train_gpnet_params
      - scale
      - benchmark
      - train.configurations.${item.run}
      - train.n_points
      - train.epochs
      - train.views_per_epoch
      - train.lr
      - train.weight_decay
      - train.lr_halve_every
      - train.schedule
      - train.warmup
      - train.lr_final
      - train.val_objects
      - train.val_views
      - train.threads
      - train.processes
      - train.device
      - train.temperature_lr
      - train.cls_grasps
      - train.cls_positive_ratio
      - pretrain.deco_dynamic_graph
      - pretrain.deco_local_conv
      - gpnet
      - scales.smoke.train
      - scales.smoke.gpnet
      - scales.long.train
      - scales.paper.train
      - scales.paper.gpnet
    outs:
      - models/${benchmark}/${item.run}_seed${item.seed}.pt
      - reports/${benchmark}/train/gpnet/${item.run}_seed${item.seed}.csv:
          cache: false
      - reports/${benchmark}/notebooks/04_gpnet_training_${item.run}_seed${item.seed}.html:
          cache: false

  evaluate_l2g:
    matrix:
      run: ${train.l2g_runs}
      seed: ${seeds}
    cmd: >-
      python -m l2g.pipeline notebooks/05_evaluation.ipynb 05_evaluation_${item.run}_seed${item.seed}
      --out reports/${benchmark}/notebooks -p run ${item.run} -p seed ${item.seed} -p split test
    deps: &evaluate_deps
      - notebooks/05_evaluation.ipynb
      - src/l2g/evaluate.py
      - src/l2g/digest.py       # the digest of the test grasps
      - src/l2g/diagnostics.py  # its diagnostics
      - src/l2g/metrics.py
      - src/l2g/models          # predict, NMS, checkpoints
      - src/l2g/train.py        # load_model
      - src/l2g/objects         # the simulated convex parts
      - src/l2g/data/views.py   # the sampled test clouds
      - src/l2g/sim
      - data/${benchmark}/benchmark
      - models/${benchmark}/${item.run}_seed${item.seed}.pt
    params: &evaluate_params
      - scale
      - benchmark
      - train.configurations
      - train.threads
      - evaluate.views
      - evaluate.n_points
      - evaluate.workers
      - evaluate.figure_objects   # the objects whose grasps the digest keeps for Figure 5.1
      - scales.smoke.evaluate
      - scales.paper.evaluate
    # Every predicted grasp goes to the .npz (DVC's cache only); git keeps the CSVs: per
    # view (written last: the evaluation finished), precision-coverage, protocols, and the
    # digest the report reads in place of the .npz (src/l2g/digest.py: outcomes by object,
    # diagnostics, their error histograms, Figure 5.1's grasps), so that a clone finishes
    # the report with no model and no .npz (docs/pipeline.md).
    outs: &evaluate_outs
      - data/${benchmark}/eval/${item.run}_seed${item.seed}_test.npz
      - reports/${benchmark}/eval/${item.run}_seed${item.seed}_test.csv:
          cache: false
      - reports/${benchmark}/eval/${item.run}_seed${item.seed}_test_precision.csv:
          cache: false
      - reports/${benchmark}/eval/${item.run}_seed${item.seed}_test_protocols.csv:
          cache: false
      - reports/${benchmark}/eval/${item.run}_seed${item.seed}_test_outcomes.csv:
          cache: false
      - reports/${benchmark}/eval/${item.run}_seed${item.seed}_test_diagnostics.csv:
          cache: false
      - reports/${benchmark}/eval/${item.run}_seed${item.seed}_test_errors.csv:
          cache: false
      - reports/${benchmark}/eval/${item.run}_seed${item.seed}_test_figure.csv:
          cache: false
      - reports/${benchmark}/notebooks/05_evaluation_${item.run}_seed${item.seed}.html:
          cache: false

  evaluate_gpnet:
    matrix:
      run: ${train.gpnet_runs}
      seed: ${seeds}
    cmd: >-
      python -m l2g.pipeline notebooks/05_evaluation.ipynb 05_evaluation_${item.run}_seed${item.seed}
      --out reports/${benchmark}/notebooks -p run ${item.run} -p seed ${item.seed} -p split test
    deps: *evaluate_deps
    params: *evaluate_params
    outs: *evaluate_outs

  domain_shift:
    # Table 5.2 compares the thesis' two headline models, GPNet (PointNet++) and L2G (DeCo)
    # (l2g.report.HEADLINE), on the shift objects, per seed.  One stage per model, which
    # needs that model alone: it runs in the session that trained it (its per-view CSV is
    # committed; the report reads nothing else of it), never waiting for both models on
    # one machine (docs/pipeline.md).
    matrix:
      run: [gpnet_pointnet2, l2g_deco]
      seed: ${seeds}
    cmd: >-
      python -m l2g.pipeline notebooks/06_domain_shift.ipynb 06_domain_shift_${item.run}_seed${item.seed}
      --out reports/${benchmark}/notebooks -p run ${item.run} -p seed ${item.seed}
    deps:
      - notebooks/06_domain_shift.ipynb
      - src/l2g/evaluate.py
      - src/l2g/metrics.py
      - src/l2g/models
      - src/l2g/train.py
      - src/l2g/objects
      - src/l2g/data/views.py
      - src/l2g/sim
      - data/${benchmark}/benchmark
      - models/${benchmark}/${item.run}_seed${item.seed}.pt
    params: &shift_params
      - scale
      - benchmark
      - train.configurations
      - train.threads
      - evaluate.views
      - evaluate.n_points
      - evaluate.workers
      - scales.smoke.evaluate
      - scales.paper.evaluate
    outs:
      - data/${benchmark}/eval/${item.run}_seed${item.seed}_shift.npz
      - reports/${benchmark}/eval/${item.run}_seed${item.seed}_shift.csv:
          cache: false
      - reports/${benchmark}/notebooks/06_domain_shift_${item.run}_seed${item.seed}.html:
          cache: false

  timing:
    # Inference time of the first seed's models (speed does not depend on the seed), as
    # released (the release@<run> stages below: git holds them), so that any clone times
    # them on its own machine with no models/; GPNet-PointNet++'s release stores float16
    # weights, cast back to float32 as it loads: the same network, the same work.
    cmd: >-
      python -m l2g.pipeline notebooks/07_timing.ipynb 07_timing --out reports/${benchmark}/notebooks
      -p seed ${seeds[0]}
    deps:
      - notebooks/07_timing.ipynb
      - src/l2g/evaluate.py
      - src/l2g/machine.py      # the CPU in Table 5.3
      - src/l2g/models
      - src/l2g/train.py
      - src/l2g/data/views.py
      - data/${benchmark}/benchmark
      - release/${benchmark}/gpnet_pointnet2.pt
      - release/${benchmark}/l2g_deco.pt
    params:
      - scale
      - benchmark
      - train.configurations
      - train.threads
      - evaluate.views
      - evaluate.n_points
      - evaluate.workers
      - scales.smoke.evaluate
      - scales.paper.evaluate
    outs:
      - reports/${benchmark}/eval/timing.csv:
          cache: false
      - reports/${benchmark}/eval/timing_per_object.csv:
          cache: false
      - reports/${benchmark}/notebooks/07_timing.html:
          cache: false

  release:
    # The shipped copies of the two headline models, git-tracked (cache: false): what a
    # fresh clone's `l2g predict` and `l2g demo` run with no `dvc repro`, the first seed's
    # model of each: release/<benchmark>/<run>.pt.  L2G-DeCo every weight bit for bit;
    # GPNet-PointNet++ (35 MB as float32, over the 30 MB a tracked file may have) in
    # float16, its Table 5.1 measured by benchmarks/half_precision.py (release/README.md).
    # Byte-deterministic (src/l2g/release.py); tests/test_release.py checks the files
    # against these stages' dvc.lock entries.
    foreach:
      l2g_deco: {flags: ""}
      gpnet_pointnet2: {flags: "--half"}
    do:
      cmd: >-
        python -m l2g.release models/${benchmark}/${curve.reported}${key}_seed${seeds[0]}.pt --out release/${benchmark}
        --name ${key} ${item.flags}
      deps:
        - src/l2g/release.py
        - src/l2g/models/checkpoint.py
        - models/${benchmark}/${curve.reported}${key}_seed${seeds[0]}.pt   # curve.reported "": the study's
      outs:
        - release/${benchmark}/${key}.pt:
            cache: false

  report:
    # Reads committed files alone (and the benchmark, which `dvc repro prepare` rebuilds
    # bit for bit): the evaluations' CSVs and digests, the training curves, the timing.  A
    # clone with no models/ and no .npz finishes the study with it (docs/pipeline.md).
    cmd: python -m l2g.pipeline notebooks/08_report.ipynb 08_report --out reports/${benchmark}/notebooks
    deps:
      - notebooks/08_report.ipynb
      - src/l2g/report
      - src/l2g/machine.py      # the CPU named beside Table 5.3
      - src/l2g/claims.py
      - src/l2g/metrics.py
      - src/l2g/diagnostics.py  # the diagnostics' figure
      - src/l2g/digest.py       # reads the evaluations' digests
      - docs/thesis_tables.csv
      - src/l2g/viz.py
      - src/l2g/config.py       # the runs' display names
      - src/l2g/train.py        # plot_history: the training curves
      - src/l2g/convergence.py  # the training table's rule
      - src/l2g/objects         # Figure 5.1's meshes and categories
      - reports/${benchmark}/data  # the objects without a successful annotated grasp
      - reports/${benchmark}/${curve.reported}eval   # the runs presented: curve.reported "" the study's
      - reports/${benchmark}/${curve.reported}train
      - reports/${benchmark}/eval/timing.csv             # the timing stage's (of the release)
      - reports/${benchmark}/eval/timing_per_object.csv
      - data/${benchmark}/benchmark  # Figure 5.1's meshes and clouds
    params:
      - scale
      - seed            # the claims' bootstrap
      - curve.reported
      - seeds
      - benchmark
      - train.l2g_runs
      - train.gpnet_runs
      - train.configurations
      - evaluate.figure_objects
    outs:
      - reports/${benchmark}/table_5_1.csv:
          cache: false
      - reports/${benchmark}/table_5_2.csv:
          cache: false
      - reports/${benchmark}/table_5_3.csv:
          cache: false
      - reports/${benchmark}/table_5_4.csv:
          cache: false
      - reports/${benchmark}/count_fair.csv:
          cache: false
      - reports/${benchmark}/protocols.csv:
          cache: false
      - reports/${benchmark}/empty_views.csv:
          cache: false
      - reports/${benchmark}/training.csv:
          cache: false
      - reports/${benchmark}/claims.csv:
          cache: false
      - reports/${benchmark}/tables.md:
          cache: false
      - reports/${benchmark}/outcomes_by_object.csv:
          cache: false
      - reports/${benchmark}/diagnostics.csv:
          cache: false
      - reports/${benchmark}/figures:
          cache: false
      - reports/${benchmark}/plots:
          cache: false
      - reports/${benchmark}/notebooks/08_report.html:
          cache: false
      - reports/${benchmark}/metrics.json:
          cache: false

  headline:
    # What `dvc metrics show` prints (the `metrics:` section below): one file per run,
    # reports/<benchmark>/headline/<run>.json, with Table 5.1's simulation success and
    # coverage at the top 10 / 100 % (metrics.json's numbers) and the timed runs' speed-up
    # over GPNet-PointNet++ (src/l2g/headline.py).  metrics.json keeps the whole set.
    cmd: python -m l2g.headline reports/${benchmark}
    deps:
      - src/l2g/headline.py
      - reports/${benchmark}/metrics.json
      - reports/${benchmark}/table_5_3.csv
    outs:
      - reports/${benchmark}/headline:
          cache: false

  # The learning curve (params.yaml `curve`; src/l2g/curve.py): the study's runs trained
  # m times longer, for each budget m >= 2 of curve.budgets (budget 1 is the study's own
  # run: never trained twice, one configuration, one number), a point per run, budget and
  # seed, each a variant of the study (models/, data/, reports/<benchmark>/variants/x<m>/).
  # The same notebooks as the study's stages, given `-p budget m` (a stage's budget is its
  # cmd: DVC reruns a stage whose cmd changed), with the same deps and params (the YAML
  # anchors above: one list), so a point whose options changed is trained again; the
  # notebooks refuse a model trained otherwise (l2g.curve.check_trained).  DVC builds
  # these matrices from params.yaml's top-level curve group (it resolves no scale); an
  # empty list (curve.budgets: [], the default) makes no stage.
  train_curve_l2g:
    matrix:
      run: ${curve.l2g_runs}
      budget: ${curve.budgets}
      seed: ${curve.seeds}
    cmd: >-
      python -m l2g.pipeline notebooks/03_l2g_training.ipynb 03_l2g_training_${item.run}_x${item.budget}_seed${item.seed}
      --out reports/${benchmark}/notebooks -p run ${item.run} -p seed ${item.seed} -p budget ${item.budget}
    deps: *train_l2g_deps
    params: *train_l2g_params
    outs:
      - models/${benchmark}/variants/x${item.budget}/${item.run}_seed${item.seed}.pt
      - reports/${benchmark}/variants/x${item.budget}/train/l2g/${item.run}_seed${item.seed}.csv:
          cache: false
      - reports/${benchmark}/notebooks/03_l2g_training_${item.run}_x${item.budget}_seed${item.seed}.html:
          cache: false

  train_curve_gpnet:
    matrix:
      run: ${curve.gpnet_runs}
      budget: ${curve.budgets}
      seed: ${curve.seeds}
    cmd: >-
      python -m l2g.pipeline notebooks/04_gpnet_training.ipynb 04_gpnet_training_${item.run}_x${item.budget}_seed${item.seed}
      --out reports/${benchmark}/notebooks -p run ${item.run} -p seed ${item.seed} -p budget ${item.budget}
    deps: *train_gpnet_deps
    params: *train_gpnet_params
    outs:
      - models/${benchmark}/variants/x${item.budget}/${item.run}_seed${item.seed}.pt
      - reports/${benchmark}/variants/x${item.budget}/train/gpnet/${item.run}_seed${item.seed}.csv:
          cache: false
      - reports/${benchmark}/notebooks/04_gpnet_training_${item.run}_x${item.budget}_seed${item.seed}.html:
          cache: false

  evaluate_curve_l2g:
    matrix:
      run: ${curve.l2g_runs}
      budget: ${curve.budgets}
      seed: ${curve.seeds}
    cmd: >-
      python -m l2g.pipeline notebooks/05_evaluation.ipynb 05_evaluation_${item.run}_x${item.budget}_seed${item.seed}
      --out reports/${benchmark}/notebooks -p run ${item.run} -p seed ${item.seed} -p split test -p budget ${item.budget}
    deps: &evaluate_curve_deps     # evaluate_l2g's, the point's model in place of the study's
      - notebooks/05_evaluation.ipynb
      - src/l2g/evaluate.py
      - src/l2g/digest.py
      - src/l2g/diagnostics.py
      - src/l2g/metrics.py
      - src/l2g/models
      - src/l2g/train.py
      - src/l2g/objects
      - src/l2g/data/views.py
      - src/l2g/sim
      - data/${benchmark}/benchmark
      - models/${benchmark}/variants/x${item.budget}/${item.run}_seed${item.seed}.pt
    params: *evaluate_params
    outs: &evaluate_curve_outs
      - data/${benchmark}/variants/x${item.budget}/eval/${item.run}_seed${item.seed}_test.npz
      - reports/${benchmark}/variants/x${item.budget}/eval/${item.run}_seed${item.seed}_test.csv:
          cache: false
      - reports/${benchmark}/variants/x${item.budget}/eval/${item.run}_seed${item.seed}_test_precision.csv:
          cache: false
      - reports/${benchmark}/variants/x${item.budget}/eval/${item.run}_seed${item.seed}_test_protocols.csv:
          cache: false
      - reports/${benchmark}/variants/x${item.budget}/eval/${item.run}_seed${item.seed}_test_outcomes.csv:
          cache: false
      - reports/${benchmark}/variants/x${item.budget}/eval/${item.run}_seed${item.seed}_test_diagnostics.csv:
          cache: false
      - reports/${benchmark}/variants/x${item.budget}/eval/${item.run}_seed${item.seed}_test_errors.csv:
          cache: false
      - reports/${benchmark}/variants/x${item.budget}/eval/${item.run}_seed${item.seed}_test_figure.csv:
          cache: false
      - reports/${benchmark}/notebooks/05_evaluation_${item.run}_x${item.budget}_seed${item.seed}.html:
          cache: false

  evaluate_curve_gpnet:
    matrix:
      run: ${curve.gpnet_runs}
      budget: ${curve.budgets}
      seed: ${curve.seeds}
    cmd: >-
      python -m l2g.pipeline notebooks/05_evaluation.ipynb 05_evaluation_${item.run}_x${item.budget}_seed${item.seed}
      --out reports/${benchmark}/notebooks -p run ${item.run} -p seed ${item.seed} -p split test -p budget ${item.budget}
    deps: *evaluate_curve_deps
    params: *evaluate_params
    outs: *evaluate_curve_outs


  # Each point on the shift objects (Table 5.2's models trained to the point's budget):
  # notebook 06 with -p budget m, its deps and params domain_shift's, the point's model
  # in place of the study's; it runs in the session that trained the point, like the test
  # evaluation above, so a later session reports it from the committed CSV alone.
  domain_shift_curve_l2g:
    matrix:
      run: ${curve.l2g_runs}
      budget: ${curve.budgets}
      seed: ${curve.seeds}
    cmd: >-
      python -m l2g.pipeline notebooks/06_domain_shift.ipynb 06_domain_shift_${item.run}_x${item.budget}_seed${item.seed}
      --out reports/${benchmark}/notebooks -p run ${item.run} -p seed ${item.seed} -p budget ${item.budget}
    deps: &shift_curve_deps
      - notebooks/06_domain_shift.ipynb
      - src/l2g/evaluate.py
      - src/l2g/metrics.py
      - src/l2g/models
      - src/l2g/train.py
      - src/l2g/objects
      - src/l2g/data/views.py
      - src/l2g/sim
      - data/${benchmark}/benchmark
      - models/${benchmark}/variants/x${item.budget}/${item.run}_seed${item.seed}.pt
    params: *shift_params
    outs: &shift_curve_outs
      - data/${benchmark}/variants/x${item.budget}/eval/${item.run}_seed${item.seed}_shift.npz
      - reports/${benchmark}/variants/x${item.budget}/eval/${item.run}_seed${item.seed}_shift.csv:
          cache: false
      - reports/${benchmark}/notebooks/06_domain_shift_${item.run}_x${item.budget}_seed${item.seed}.html:
          cache: false

  domain_shift_curve_gpnet:
    matrix:
      run: ${curve.gpnet_runs}
      budget: ${curve.budgets}
      seed: ${curve.seeds}
    cmd: >-
      python -m l2g.pipeline notebooks/06_domain_shift.ipynb 06_domain_shift_${item.run}_x${item.budget}_seed${item.seed}
      --out reports/${benchmark}/notebooks -p run ${item.run} -p seed ${item.seed} -p budget ${item.budget}
    deps: *shift_curve_deps
    params: *shift_params
    outs: *shift_curve_outs
  learning_curve:
    # Gathers every point (the study's runs as budget 1 and the curve's stages above) into
    # reports/<benchmark>/learning_curve.csv (`dvc plots show` draws it) and
    # learning_curve.png, beside it: reports/<benchmark>/figures/ is the report stage's
    # output, which no other stage may write into.  DVC has no per-point deps in a stage
    # without a matrix: it depends on the folders the points are in (the study's train/
    # and eval/, and variants/, which must exist: each benchmark's holds a README).  A
    # point is refused where it is unfinished (no per-view CSV, which the evaluation
    # writes last) or its history is not its budget's.
    cmd: python -m l2g.pipeline notebooks/09_learning_curve.ipynb 09_learning_curve --out reports/${benchmark}/notebooks
    deps:
      - notebooks/09_learning_curve.ipynb
      - src/l2g/curve.py
      - src/l2g/metrics.py      # the per-view CSVs' summary
      - src/l2g/config.py       # the runs' display names
      - reports/${benchmark}/train
      - reports/${benchmark}/eval
      - reports/${benchmark}/variants
      - reports/${benchmark}/table_5_1.csv   # the thesis' value of each run
    params:
      - scale
      - benchmark
      - seeds
      - curve
      - train.configurations
      - train.epochs
      - train.views_per_epoch
      - train.lr
      - l2g.epochs_factor
      - scales.smoke.train
      - scales.smoke.l2g
      - scales.long.train
      - scales.paper.train
      - scales.paper.l2g
    outs:
      - reports/${benchmark}/learning_curve.csv:
          cache: false
      - reports/${benchmark}/learning_curve.png:
          cache: false
      - reports/${benchmark}/notebooks/09_learning_curve.html:
          cache: false

# `dvc metrics show`: a row per benchmark and run (reports/<benchmark>/headline/<run>.json,
# the `headline` stage), a column per number: both benchmarks in one table of ~100
# columns.  Each benchmark is named, since the other one's committed report is shown too;
# a benchmark of your own: add its folder.  `dvc metrics diff` compares these across
# revisions.  metrics.json (with the claims' verdicts) and pretrain_metrics.json are plain
# outputs, still shown on request: `dvc metrics show reports/<benchmark>/pretrain_metrics.json`
# (a row of 150 columns), `dvc metrics show --json reports/<benchmark>/metrics.json`.
metrics:
  - reports/procedural/headline
  - reports/gpnet/headline

# `dvc plots show` (or `dvc plots diff` across experiments) writes dvc_plots/index.html for
# the benchmark params.yaml names (DVC resolves ${benchmark} here as in the stages): a
# chart per training run and seed (each method's own loss on its own axis, never two
# methods' on one), one precision-coverage chart of every run, and the learning curve
# (reports/<benchmark>/learning_curve.csv, the learning_curve stage: simulation success
# at the top 10 % against training views, a line per run (and option set, in the rows
# python -m l2g.learning_curve wrote before) through the mean of its seeds, each seed a dot). No run is named here: a folder target draws every CSV in
# it, and precision-coverage and the learning curve colour their lines by the CSV's rows,
# so an added run appears in each. Templates: .dvc/plots/*.json; the page (.dvc/config
# plots.html_template) carries Vega inline, so it draws offline.
plots:
  - reports/${benchmark}/train/l2g:
      template: training
      x: epoch
      y: [train_total, val_total, train_cls_accuracy, val_cls_accuracy]
      x_label: epoch
      y_label: L2G total loss
  - reports/${benchmark}/train/gpnet:
      template: training
      x: epoch
      y: [train_total, val_total, train_grasp_accuracy, val_grasp_accuracy]
      x_label: epoch
      y_label: GPNet total loss
  - reports/${benchmark}/plots/precision_coverage.csv:
      template: precision_coverage
      title: Precision vs coverage over score thresholds (test objects; original evaluator, interpolated)
      x: coverage_pct
      y: precision_pct
      x_label: coverage (%)
      y_label: 'precision: simulation success (%)'
  - reports/${benchmark}/learning_curve.csv:
      template: learning_curve
      title: 'Simulation success against training views (lines: the mean over seeds; dots: each seed)'
      x: train_views
      y: sim_top10
      x_label: training views seen (log scale)
      y_label: simulation success, top 10 % of grasps (%)
