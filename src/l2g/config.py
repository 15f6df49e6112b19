"""The study's parameters: `params.yaml`, one scale selected, validated strictly.

`params.yaml` holds the default-scale values in one group per stage (`prepare`,
`pretrain`, `train`, `l2g`, `gpnet`, `evaluate`), `curve` (the learning curve: the study's runs
trained longer; dvc.yaml's matrices read it as it stands, so no scale changes it),
`simulation` (where every simulation runs: the backend, which changes no output) and, under `scales:`, the keys that
the `smoke`, `long` and `paper` scales change.  The top-level `scale:` key picks one.
The top-level `benchmark:` key picks the objects, one entry of `benchmarks:` (each a
set of `prepare` keys: where the objects come from, how many); its data, models and
reports live under its own name (:mod:`l2g.study`).  `seed` seeds the data and the
pretraining; `seeds` lists the seeds each run is trained and evaluated with.
:func:`load_params` merges the benchmark's keys, then the chosen scale's overrides
into the groups and checks every key against the dataclasses below: an unknown or
mistyped key, a missing key or a value of the wrong type fails at once with a
message naming it.
"""
from __future__ import annotations

import dataclasses
import difflib
import re
import typing
from pathlib import Path
from typing import Any

import yaml

SCALES = ("smoke", "default", "long", "paper")


class ConfigError(ValueError):
    """A problem in params.yaml, with the offending key in the message."""


@dataclasses.dataclass(frozen=True)
class Prepare:
    n_train: int            # training objects (GPNet: 195)
    n_test: int             # test objects (GPNet: 30)
    n_shift: int            # domain-shift objects (Table 5.2: 15)
    pairs_per_object: int   # antipodal contact pairs sampled per object (x 9-18 pitches)
    train_views: int        # rendered views per training object
    test_views: int         # rendered views per test / shift object (evaluation: 0-4)
    density: float | None   # kg/m^3 for object masses; null = GPNet's mass = 2 * volume
    workers: int            # simulation processes
    n_pretrain_shapes: int  # extra unlabelled shapes from pybullet_data for DeCo
    objects: str            # train/test objects: "procedural" or GPNet-simulator's gpnet_data/ folder
    shift_objects: str      # domain-shift objects: "procedural" or a folder of meshes (e.g. YCB)


@dataclasses.dataclass(frozen=True)
class Pretrain:
    n_points: int
    epochs: int
    batch_size: int
    lr: float
    views_per_shape: int    # partial views of training objects used as unlabelled shapes
    threads: int
    deco_dynamic_graph: bool  # DeCo rebuilds kNN graphs on features (published) or reuses the xyz graph (CPU)
    deco_local_conv: str      # DeCo's local convolution: gpdnet (GPDNet's, as published) or mean_edgeconv


@dataclasses.dataclass(frozen=True)
class Train:
    l2g_runs: list          # L2G configurations trained by `dvc repro` (keys of `configurations`)
    gpnet_runs: list        # GPNet configurations trained by `dvc repro`
    configurations: dict    # name -> {method, encoder, pretrained, classifier_variant}
    n_points: int           # points per view fed to the network
    epochs: int
    views_per_epoch: int    # training views drawn per epoch (all objects, seeded)
    lr: float
    weight_decay: float
    lr_halve_every: int     # epochs (schedule step)
    schedule: str           # step: halved every lr_halve_every epochs; cosine: warm-up, then cosine to lr_final
    warmup: float           # cosine: the share of the run's steps the rate rises linearly from ~0 to lr
    lr_final: float         # cosine: the rate of the last step
    val_objects: int        # training objects held out for validation curves
    val_views: int          # views 0..val_views-1 of each of them are validated every epoch
    cls_grasps: int         # ground-truth grasps fed to the classifier per view
    cls_positive_ratio: float
    threads: int            # torch threads in all (each of `processes` replicas: threads // processes)
    processes: int          # data-parallel replicas (l2g.parallel); 1: none
    device: str             # auto (cuda when available, else cpu), cpu or cuda
    temperature_lr: float   # the sampler temperature's own Adam rate (never halved)


#: Learning-rate schedules (``train.schedule``) and GPNet's optimizers (``gpnet.optimizer``).
SCHEDULES = ("step", "cosine")
OPTIMIZERS = ("adam", "sgd")

#: L2G's options (``l2g.classifier_fusion``, ``l2g.init``; :class:`l2g.models.l2g.L2G`
#: checks its arguments against the same tuples).  before_pool: the original adds the
#: grasp embedding to each neighbour feature before the classifier's pooling convolution
#: and its ReLU; after_pool: to the pooled feature (this study's first builds).  kaiming:
#: the original's head initialisation; torch: PyTorch's default.
CLASSIFIER_FUSIONS = ("before_pool", "after_pool")
INITS = ("kaiming", "torch")


@dataclasses.dataclass(frozen=True)
class L2GParams:
    n_samples: int
    project_k: int
    neighbourhood: int
    w_simp: float
    w_proj: float
    w_reg: float
    w_quat: float
    w_cls: float
    epochs_factor: int      # L2G trains this many times train.epochs (and lr_halve_every)
    classifier_fusion: str  # before_pool (the original) or after_pool (see models/l2g.py)
    init: str               # kaiming (the original's heads) or torch (PyTorch's default)


@dataclasses.dataclass(frozen=True)
class GPNetParams:
    grid_size: int
    grid_pitch: float
    gate: float
    positive_radius: float
    max_proposals_train: int
    w_angle: float
    optimizer: str          # adam (ours) or sgd (GPNet's original: SGD with momentum)
    momentum: float         # sgd's momentum


@dataclasses.dataclass(frozen=True)
class Curve:
    """The learning curve (dvc.yaml's train_curve_* / evaluate_curve_* stages, whose
    matrices DVC reads from this top-level group: no scale can change it)."""
    l2g_runs: list          # L2G runs trained longer (each one of train.l2g_runs)
    gpnet_runs: list        # GPNet ones (each one of train.gpnet_runs)
    budgets: list           # multiples m >= 2 of the study's training; the study's own runs are m = 1
    seeds: list             # seeds of each point (each one of `seeds`)
    # the runs the report, the release and the timing present: "" the study's own, or
    # "variants/x<m>/" (m one of budgets): the points of budget m, every study run and seed
    reported: str


@dataclasses.dataclass(frozen=True)
class Evaluate:
    views: int              # test views 0..views-1 of every test / shift object
    n_points: int
    workers: int
    figure_objects: int     # objects drawn in Figure 5.1


#: Where simulations run (``simulation.backend``): see :mod:`l2g.sim.backend`.
SIMULATION_BACKENDS = ("local", "ray")


@dataclasses.dataclass(frozen=True)
class Simulation:
    backend: str             # local (this machine's process pool) or ray (a Ray cluster)
    ray_address: str | None  # the Ray cluster (ray backend); null: $RAY_ADDRESS, else a local instance


@dataclasses.dataclass(frozen=True)
class Params:
    scale: str
    seed: int               # data, pretraining and the claims' bootstrap; a run's seed in train/evaluate stages
    benchmark: str          # the objects: a key of `benchmarks` (data, models, reports under its name)
    seeds: list             # each run is trained and evaluated once per seed
    prepare: Prepare
    pretrain: Pretrain
    train: Train
    l2g: L2GParams
    gpnet: GPNetParams
    evaluate: Evaluate
    curve: Curve            # the learning curve: the study's runs trained `budgets` times longer
    simulation: Simulation  # never changes a byte of any output: in no stage's params (dvc.yaml)

    @property
    def groups(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}


_TOP = ("scale", "seed", "benchmark", "seeds")
_GROUPS = {f.name: f.type for f in dataclasses.fields(Params) if f.name not in _TOP}
BENCHMARK_NAME = re.compile(r"^[a-z][a-z0-9_]*$")


def _group_class(name: str) -> type:
    return typing.get_type_hints(Params)[name]


def _check_keys(where: str, given: dict, known: list[str], require_all: bool) -> None:
    for key in given:
        if key not in known:
            close = difflib.get_close_matches(key, known, n=1)
            hint = f" (did you mean '{close[0]}'?)" if close else f" (known: {', '.join(known)})"
            raise ConfigError(f"params.yaml: unknown key '{where}{key}'{hint}")
    if require_all:
        for key in known:
            if key not in given:
                raise ConfigError(f"params.yaml: missing key '{where}{key}'")


def _check_type(where: str, value: Any, hint: Any) -> Any:
    hints = typing.get_args(hint) if typing.get_origin(hint) in (typing.Union, __import__("types").UnionType) else (hint,)
    if value is None and type(None) in hints:
        return None
    for h in hints:
        if h is float and isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)
        if h is int and isinstance(value, int) and not isinstance(value, bool):
            return value
        if h in (list, dict, str, bool) and isinstance(value, h):
            return value
    names = " or ".join(getattr(h, "__name__", str(h)) for h in hints)
    raise ConfigError(f"params.yaml: '{where}' should be {names}, got {value!r}")


def _build(group: str, values: dict) -> Any:
    cls = _group_class(group)
    hints = typing.get_type_hints(cls)
    known = [f.name for f in dataclasses.fields(cls)]
    if not isinstance(values, dict):
        raise ConfigError(f"params.yaml: '{group}' should be a mapping")
    _check_keys(f"{group}.", values, known, require_all=True)
    return cls(**{k: _check_type(f"{group}.{k}", values[k], hints[k]) for k in known})


def load_params(path: str | Path = "params.yaml", scale: str | None = None, seed: int | None = None,
                overrides: dict[str, Any] | None = None) -> Params:
    """Read, merge the benchmark's and the selected scale's keys into, and validate
    `params.yaml`.  ``seed`` (a train or evaluate stage's seed, one of ``seeds``)
    replaces the file's ``seed``.  ``overrides`` maps dotted keys to values set before
    anything is checked, as ``dvc exp run -S key=value`` would (``{"l2g.init": "kaiming"}``)."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: no such parameter file")
    raw = yaml.safe_load(path.read_text()) or {}
    for key, value in (overrides or {}).items():
        _set_dotted(raw, key, value)
    top = [*_TOP, "benchmarks", "scales", *_GROUPS]
    _check_keys("", raw, top, require_all=True)
    scale = scale or raw["scale"]
    if scale not in SCALES:
        raise ConfigError(f"params.yaml: 'scale' must be one of {', '.join(SCALES)}, got {scale!r}")
    overrides_by_scale = raw["scales"] or {}
    _check_keys("scales.", overrides_by_scale, [s for s in SCALES if s != "default"], require_all=False)
    groups = {g: dict(raw[g] or {}) for g in _GROUPS}
    # Every key, in a group or in a scale's override, is checked against the dataclass
    # (never against the file's own keys, which may hold the typo).
    fields = {g: [f.name for f in dataclasses.fields(_group_class(g))] for g in _GROUPS}
    for g, values in groups.items():
        _check_keys(f"{g}.", values, fields[g], require_all=False)
    benchmark = _check_benchmark(raw, fields["prepare"])
    groups["prepare"].update(raw["benchmarks"][benchmark] or {})
    for name, overrides in overrides_by_scale.items():
        overrides = overrides or {}
        _check_keys(f"scales.{name}.", overrides, list(_GROUPS), require_all=False)
        if "curve" in overrides:
            raise ConfigError(f"params.yaml: 'scales.{name}.curve': no scale may change the learning curve, since "
                              "DVC reads dvc.yaml's curve matrices from the top-level curve group; set curve.budgets "
                              "itself (dvc exp run -S 'curve.budgets=[2]')")
        for g, values in overrides.items():
            _check_keys(f"scales.{name}.{g}.", values or {}, fields[g], require_all=False)
            if name == scale:
                groups[g].update(values or {})
    seed = _check_type("seed", raw["seed"] if seed is None else seed, int)
    seeds = _check_type("seeds", raw["seeds"], list)
    if not seeds or len(set(seeds)) < len(seeds) or not all(isinstance(s, int) and not isinstance(s, bool) for s in seeds):
        raise ConfigError(f"params.yaml: 'seeds' should be a non-empty list of distinct integers, got {seeds!r}")
    params = Params(scale=scale, seed=seed, benchmark=benchmark, seeds=seeds,
                    **{g: _build(g, v) for g, v in groups.items()})
    _check_runs(params.train)
    _check_curve(params)
    _check_l2g(params.l2g)
    _check_schedule(params.train, params.gpnet)
    _check_pretrain(params.pretrain)
    _check_simulation(params.simulation)
    return params


def _set_dotted(raw: dict, key: str, value: Any) -> None:
    """Set ``a.b.c`` in the nested dict; every level but the last must exist (a typo in
    a group's name fails here, one in a field's name in the checks that follow)."""
    *groups, last = key.split(".")
    node = raw
    for i, name in enumerate(groups):
        if not isinstance(node.get(name), dict):
            raise ConfigError(f"override {key!r}: params.yaml has no group {'.'.join(groups[:i + 1])!r}")
        node = node[name]
    node[last] = value


def _check_l2g(p: L2GParams) -> None:
    for key, value, choices in (("classifier_fusion", p.classifier_fusion, CLASSIFIER_FUSIONS),
                                ("init", p.init, INITS)):
        if value not in choices:
            raise ConfigError(f"params.yaml: l2g.{key} must be one of {', '.join(choices)}, got {value!r}")


def _check_schedule(t: Train, g: GPNetParams) -> None:
    if t.schedule not in SCHEDULES:
        raise ConfigError(f"params.yaml: train.schedule must be one of {', '.join(SCHEDULES)}, got {t.schedule!r}")
    if not 0.0 <= t.warmup < 1.0:
        raise ConfigError(f"params.yaml: train.warmup is a share of the run's steps, in [0, 1); got {t.warmup!r}")
    if not 0.0 <= t.lr_final <= t.lr:
        raise ConfigError(f"params.yaml: train.lr_final must lie in [0, train.lr = {t.lr:g}]; got {t.lr_final!r}")
    if t.processes < 1 or t.views_per_epoch % t.processes:
        raise ConfigError(f"params.yaml: train.processes must be >= 1 and divide train.views_per_epoch "
                          f"({t.views_per_epoch}); got {t.processes}")
    if g.optimizer not in OPTIMIZERS:
        raise ConfigError(f"params.yaml: gpnet.optimizer must be one of {', '.join(OPTIMIZERS)}, got {g.optimizer!r}")
    if not 0.0 <= g.momentum < 1.0:
        raise ConfigError(f"params.yaml: gpnet.momentum must lie in [0, 1); got {g.momentum!r}")


def _check_benchmark(raw: dict, prepare_fields: list[str]) -> str:
    """The chosen benchmark's name; every entry of ``benchmarks`` holds ``prepare`` keys."""
    entries = raw["benchmarks"]
    if not isinstance(entries, dict) or not entries:
        raise ConfigError("params.yaml: 'benchmarks' should map each benchmark's name to its prepare keys")
    for name, keys in entries.items():
        if not isinstance(name, str) or not BENCHMARK_NAME.match(name):
            raise ConfigError(f"params.yaml: benchmark name {name!r} should be lower case letters, digits and _ "
                              "(it names folders)")
        if not isinstance(keys, dict):
            raise ConfigError(f"params.yaml: 'benchmarks.{name}' should be a mapping of prepare keys")
        _check_keys(f"benchmarks.{name}.", keys, prepare_fields, require_all=False)
        for key in ("objects", "shift_objects"):
            if key not in keys:
                raise ConfigError(f"params.yaml: missing key 'benchmarks.{name}.{key}' (where its objects come from)")
    benchmark = raw["benchmark"]
    if benchmark not in entries:
        close = difflib.get_close_matches(str(benchmark), list(entries), n=1)
        hint = f" (did you mean '{close[0]}'?)" if close else f" (known: {', '.join(entries)})"
        raise ConfigError(f"params.yaml: 'benchmark' names no entry of 'benchmarks': {benchmark!r}{hint}")
    return benchmark


METHOD_NAMES = {"l2g": "L2G", "gpnet": "GPNet"}
ENCODER_NAMES = {"deco": "DeCo", "pointnet2": "PointNet++", "pointnet": "PointNet"}


def run_name(configuration: dict) -> str:
    """A run's display name, the one every table, figure and label uses (the run's id,
    its key in ``train.configurations``, names its files): method-encoder as the thesis
    writes it (``L2G-DeCo``, ``GPNet-PointNet++``), ``(from scratch)`` for an encoder that
    could be pretrained and is not, and ``, classifier variant`` for L2G's variant."""
    name = f"{METHOD_NAMES[configuration['method']]}-{ENCODER_NAMES[configuration['encoder']]}"
    if configuration["encoder"] == "deco" and not configuration["pretrained"]:
        name += " (from scratch)"
    if configuration.get("classifier_variant"):
        name += ", classifier variant"
    return name


#: DeCo's local convolutions (``pretrain.deco_local_conv``): GPDNet's (as published) and
#: the mean-aggregated EdgeConv (:class:`l2g.models.encoders.DeCoEncoder` checks its
#: ``local_conv`` against the same tuple).
DECO_LOCAL_CONVS = ("gpdnet", "mean_edgeconv")


def _check_pretrain(pretrain: Pretrain) -> None:
    if pretrain.deco_local_conv not in DECO_LOCAL_CONVS:
        raise ConfigError(f"params.yaml: pretrain.deco_local_conv must be one of {', '.join(DECO_LOCAL_CONVS)}, "
                          f"got {pretrain.deco_local_conv!r}")


def _check_simulation(s: Simulation) -> None:
    if s.backend not in SIMULATION_BACKENDS:
        raise ConfigError(f"params.yaml: simulation.backend must be one of {', '.join(SIMULATION_BACKENDS)}, "
                          f"got {s.backend!r}")
    if s.ray_address is not None and not s.ray_address.strip():
        raise ConfigError("params.yaml: simulation.ray_address should be a Ray address (host:port, ray://host:port "
                          "or auto) or null, got an empty string")


def _check_curve(params: Params) -> None:
    """curve.budgets: distinct integers >= 2 (1 is the study itself: one configuration,
    one number); its runs among the study's, its seeds among `seeds`."""
    c = params.curve
    budgets = c.budgets
    if not all(isinstance(b, int) and not isinstance(b, bool) for b in budgets) or len(set(budgets)) < len(budgets):
        raise ConfigError(f"params.yaml: 'curve.budgets' should be a list of distinct integers, got {budgets!r}")
    if 1 in budgets:
        raise ConfigError("params.yaml: curve.budgets lists 1, the study's own training: its runs are the curve's "
                          "budget-1 points already (one configuration, one number); list budgets >= 2 only")
    if any(b < 1 for b in budgets):
        raise ConfigError(f"params.yaml: curve.budgets should be whole multiples >= 2 of the training, got {budgets!r}")
    for key, runs, study_key, study_runs in (("l2g_runs", c.l2g_runs, "train.l2g_runs", params.train.l2g_runs),
                                             ("gpnet_runs", c.gpnet_runs, "train.gpnet_runs", params.train.gpnet_runs)):
        for run in runs:
            if run not in study_runs:
                raise ConfigError(f"params.yaml: curve.{key} lists '{run}', which is not in {study_key} "
                                  f"({', '.join(map(str, study_runs)) or 'empty'}): the curve's budget 1 is the study's run")
        if len(set(runs)) < len(runs):
            raise ConfigError(f"params.yaml: curve.{key} lists a run twice: {runs!r}")
    if not c.l2g_runs and not c.gpnet_runs:
        raise ConfigError("params.yaml: the curve has no run: curve.l2g_runs and curve.gpnet_runs are both empty")
    if (not c.seeds or len(set(c.seeds)) < len(c.seeds)
            or not all(isinstance(s, int) and not isinstance(s, bool) for s in c.seeds)):
        raise ConfigError(f"params.yaml: 'curve.seeds' should be a non-empty list of distinct integers, got {c.seeds!r}")
    for seed in c.seeds:
        if seed not in params.seeds:
            raise ConfigError(f"params.yaml: curve.seeds lists {seed}, which is not in seeds {params.seeds!r}: "
                              "the curve's budget 1 is the study's run of that seed")
    if c.reported:
        allowed = [f"variants/x{b}/" for b in budgets]
        if c.reported not in allowed:
            raise ConfigError(f"params.yaml: curve.reported is '' (the study's own runs) or 'variants/x<m>/' with m "
                              f"one of curve.budgets ({', '.join(allowed) or 'none listed'}); got {c.reported!r}")
        missing = [r for r in (*params.train.l2g_runs, *params.train.gpnet_runs) if r not in (*c.l2g_runs, *c.gpnet_runs)]
        if missing or sorted(c.seeds) != sorted(params.seeds):
            raise ConfigError(f"params.yaml: curve.reported = {c.reported!r} presents the curve's points in place of "
                              "the study's runs, so the curve lists every study run and seed: "
                              + (f"add {', '.join(missing)} to curve.l2g_runs / curve.gpnet_runs" if missing
                                 else f"curve.seeds {c.seeds!r} should be seeds {params.seeds!r}"))


def _check_runs(train: Train) -> None:
    known_methods, known_encoders = ("l2g", "gpnet"), ("deco", "pointnet2", "pointnet")
    config_keys = ["method", "encoder", "pretrained", "classifier_variant"]
    for name, conf in train.configurations.items():
        _check_keys(f"train.configurations.{name}.", conf, config_keys, require_all=True)
        if conf["method"] not in known_methods:
            raise ConfigError(f"params.yaml: train.configurations.{name}.method must be one of {known_methods}")
        if conf["encoder"] not in known_encoders:
            raise ConfigError(f"params.yaml: train.configurations.{name}.encoder must be one of {known_encoders}")
        if conf["pretrained"] and conf["encoder"] != "deco":
            raise ConfigError(f"params.yaml: train.configurations.{name}: only the deco encoder is pretrained")
    if train.device not in ("auto", "cpu", "cuda"):
        raise ConfigError(f"params.yaml: train.device must be auto, cpu or cuda, got {train.device!r}")
    lists = {"train.l2g_runs": (train.l2g_runs, "l2g"), "train.gpnet_runs": (train.gpnet_runs, "gpnet"),
}
    for key, (runs, method) in lists.items():
        for run in runs:
            if run not in train.configurations:
                close = difflib.get_close_matches(str(run), list(train.configurations), n=1)
                hint = f" (did you mean '{close[0]}'?)" if close else ""
                raise ConfigError(f"params.yaml: {key} names unknown configuration '{run}'{hint}")
            if method and train.configurations[run]["method"] != method:
                raise ConfigError(f"params.yaml: {key} lists '{run}', which is not a {method} configuration")
