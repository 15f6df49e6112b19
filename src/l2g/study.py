"""Where the study's stages read and write: one folder per benchmark, one file per run
and seed.

A benchmark (params.yaml ``benchmark:``, e.g. ``procedural`` or ``gpnet``) keeps all of
its files under its own name, so several live side by side and are committed together::

    data/<benchmark>/benchmark/            GPNet's layout (l2g.data.layout): objects, views, grasps
    data/<benchmark>/pretrain_shapes.npz   unlabelled shapes for DeCo
    data/<benchmark>/eval/<key>_<split>.npz      every predicted grasp and its verdict
    models/<benchmark>/deco_pretrained.pt
    models/<benchmark>/<key>.pt
    release/<benchmark>/<run>.pt           the shipped copy of a run's first-seed model (git)
    reports/<benchmark>/                   tables.md, the tables' CSVs, metrics.json, figures/,
                                           plots/, notebooks/, data/, eval/, train/<method>/

where ``<key>`` is ``<run>_seed<k>``: the run's id (a key of ``train.configurations``)
and the seed it was trained and evaluated with (one of params.yaml's ``seeds``).
dvc.yaml spells the same paths; tests/test_study.py checks that the two agree.

Variants of the study keep their models, predictions and reports in a
``variants/<name>/`` folder of the same three places, and share the benchmark's data and
pretrained encoder: the learning curve's points of budget ``m`` (dvc.yaml's
``*_curve_*`` stages, :mod:`l2g.curve`) in ``variants/x<m>/``, and the experiments
outside the pipeline (``l2g.learning_curve``: other model options) in folders named by
their options.  The report presents either the study's runs or one budget's points
(:meth:`Study.reported`, params.yaml's ``curve.reported``).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path


def run_key(run: str, seed: int) -> str:
    """The name of a run's files for one seed: ``l2g_deco_seed0``."""
    return f"{run}_seed{int(seed)}"


@dataclass(frozen=True)
class Study:
    benchmark: str
    root: Path = Path(".")
    variant: str = ""       # "" is the pipeline's own study; else variants/<variant>/
    # the variant's runs (models, predictions, train/, eval/) under the benchmark's own
    # report, figures, data reports and timing: the study the report presents (`reported`)
    runs_only: bool = False

    def _own(self, base: Path) -> Path:
        return base / "variants" / self.variant if self.variant else base

    @classmethod
    def of(cls, params, root: str | Path = ".") -> "Study":
        return cls(params.benchmark, Path(root))

    @classmethod
    def reported(cls, params, root: str | Path = ".") -> "Study":
        """The runs the report, the release and the timing present (params.yaml's
        ``curve.reported``): the study's own, or the learning curve's points of one budget
        (``variants/x<m>/``), reported in the benchmark's own reports folder."""
        variant = params.curve.reported.removeprefix("variants/").rstrip("/")
        return cls(params.benchmark, Path(root), variant, runs_only=bool(variant))

    # ------------------------------------------------------------------ data
    @property
    def data_dir(self) -> Path:
        return self.root / "data" / self.benchmark

    @property
    def data_root(self) -> Path:
        """The prepared benchmark in GPNet's layout."""
        return self.data_dir / "benchmark"

    @property
    def pretrain_shapes(self) -> Path:
        return self.data_dir / "pretrain_shapes.npz"

    def predictions(self, run: str, seed: int, split: str) -> Path:
        return self._own(self.data_dir) / "eval" / f"{run_key(run, seed)}_{split}.npz"

    # ------------------------------------------------------------------ models
    @property
    def models(self) -> Path:
        return self._own(self.root / "models" / self.benchmark)

    @property
    def encoder(self) -> Path:
        """The benchmark's pretrained DeCo (shared by its variants)."""
        return self.root / "models" / self.benchmark / "deco_pretrained.pt"

    def model(self, run: str, seed: int) -> Path:
        return self.models / f"{run_key(run, seed)}.pt"

    def release(self, run: str) -> Path:
        """The git-tracked copy of a run's first-seed model (dvc.yaml's ``release@<run>``,
        :mod:`l2g.release`): what a clone without ``models/`` still holds."""
        return self.root / "release" / self.benchmark / f"{run}.pt"

    # ------------------------------------------------------------------ reports
    @property
    def reports(self) -> Path:
        return self.root / "reports" / self.benchmark if self.runs_only else self.run_reports

    @property
    def run_reports(self) -> Path:
        """Where the runs' committed CSVs live: ``train/`` and ``eval/``."""
        return self._own(self.root / "reports" / self.benchmark)

    @property
    def notebooks(self) -> Path:
        return self.reports / "notebooks"

    @property
    def figures(self) -> Path:
        return self.reports / "figures"

    @property
    def plots(self) -> Path:
        return self.reports / "plots"

    @property
    def data_reports(self) -> Path:
        return self.reports / "data"

    @property
    def eval_dir(self) -> Path:
        return self.run_reports / "eval"

    @property
    def train_dir(self) -> Path:
        return self.run_reports / "train"

    def training_csv(self, method: str, run: str, seed: int) -> Path:
        return self.train_dir / method / f"{run_key(run, seed)}.csv"

    def evaluation_csv(self, run: str, seed: int, split: str, kind: str | None = None) -> Path:
        """Per view (``kind`` None), or, of the test split, ``precision`` / ``protocols`` and
        the digest of its grasps (:data:`l2g.digest.KINDS`)."""
        return self.eval_dir / f"{run_key(run, seed)}_{split}{'_' + kind if kind else ''}.csv"

    @property
    def timing(self) -> Path:
        return self.reports / "eval" / "timing.csv"

    @property
    def timing_per_object(self) -> Path:
        return self.reports / "eval" / "timing_per_object.csv"

    @property
    def pretrain_metrics(self) -> Path:
        return self.reports / "pretrain_metrics.json"
