"""Which runs the report holds (params.yaml's lists) and the evaluation outputs it reads
of them."""
from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import pandas as pd

from l2g.config import run_name
from l2g.study import run_key

#: The thesis' two headline models (GPNet, L2G): Table 5.2, Table 5.3, the claims, Figure 5.1.
HEADLINE = ("gpnet_pointnet2", "l2g_deco")


@dataclasses.dataclass(frozen=True)
class Runs:
    """The study's runs as params.yaml lists them (ids), and what each table shows."""
    names: dict            # id -> display name, every evaluated run, in Table 5.1's order
    table_5_1: list        # GPNet runs, then L2G runs, classifier variants left out
    variants: list         # L2G classifier variants (Table 5.4, each beside the base)
    base: str              # the L2G run the variants are compared with
    headline: tuple        # (GPNet run, L2G run)

    def name(self, run: str) -> str:
        return self.names[run]


def study_runs(params) -> Runs:
    """The runs of params.yaml's ``train.gpnet_runs`` and ``train.l2g_runs``; a headline run
    missing from them is an error naming the key."""
    t = params.train
    listed = [*t.gpnet_runs, *t.l2g_runs]
    for run, key in zip(HEADLINE, ("train.gpnet_runs", "train.l2g_runs")):
        if run not in listed:
            raise ValueError(f"params.yaml: {key} must list '{run}' (the thesis' headline model: Tables 5.2, "
                             "5.3, the claims and Figure 5.1 compare it)")
    confs = t.configurations
    names = {r: run_name(confs[r]) for r in dict.fromkeys(listed)}
    if len(set(names.values())) < len(names):
        raise ValueError("params.yaml: two listed runs have the same configuration (the same display name): "
                         + ", ".join(names))
    variants = [r for r in names if confs[r].get("classifier_variant")]
    return Runs(names=names, table_5_1=[r for r in names if r not in variants], variants=variants,
                base=HEADLINE[1], headline=HEADLINE)


# --------------------------------------------------------------------------- reading the evaluation
def read_output(path: Path) -> pd.DataFrame:
    """A stage's CSV; a missing one is an error saying which stages make it."""
    if not path.is_file():
        raise ValueError(f"{path}: missing; run the evaluation stages first (dvc repro)")
    return pd.read_csv(path)


def read_seeds(study, run: str, seeds, split: str, kind: str | None = None) -> pd.DataFrame:
    """A run's evaluation CSV of every seed, one frame with a ``seed`` column."""
    return pd.concat([read_output(study.evaluation_csv(run, s, split, kind)).assign(seed=int(s)) for s in seeds],
                     ignore_index=True)


def evaluated_runs(study, split: str = "test") -> dict[str, list[int]]:
    """Every run with a per-view CSV of ``split`` in ``study.eval_dir`` (committed ones
    included) and its seeds there, both sorted: ``{"l2g_deco": [0, 1, 2], ...}``."""
    pattern = re.compile(rf"(.+)_seed(\d+)_{re.escape(split)}\.csv")
    found: dict[str, list[int]] = {}
    for path in sorted(study.eval_dir.glob(f"*_seed*_{split}.csv")):
        match = pattern.fullmatch(path.name)
        if match:
            found.setdefault(match.group(1), []).append(int(match.group(2)))
    return {run: sorted(seeds) for run, seeds in sorted(found.items())}


def read_history(study, run: str, seed: int) -> pd.DataFrame:
    """A run's training CSV of one seed (``train/<method>/<run>_seed<k>.csv``, whichever
    method's folder holds it); a missing one is an error naming where it was looked for."""
    found = sorted(study.train_dir.glob(f"*/{run_key(run, seed)}.csv"))
    if not found:
        raise ValueError(f"{study.train_dir / '<method>' / (run_key(run, seed) + '.csv')}: missing "
                         "(the training CSV that the train stage writes beside the evaluation's)")
    return pd.read_csv(found[0])


def mean_precision(study, run: str, seeds) -> pd.DataFrame:
    """The precision-coverage rows of a run (per score threshold), averaged over its seeds."""
    frames = [read_output(study.evaluation_csv(run, s, "test", "precision")) for s in seeds]
    if len(frames) == 1:
        return frames[0]
    pc = pd.concat(frames).groupby("threshold", sort=True).mean(numeric_only=True).reset_index()
    pc["on_curve"] = pc["on_curve"] > 0   # a threshold on the curve of any seed
    return pc


@dataclasses.dataclass(frozen=True)
class Evaluations:
    """What the report reads of the evaluation stages, every seed of the runs."""
    per_view: dict                   # (run id, split) -> headline per-view rows (test: every run; shift: headline)
    protocols: dict                  # display name -> per-view rows of every protocol, test objects
    timing: pd.DataFrame             # Table 5.3's measurements: method, run, min_s, max_s, mean_s, machine
    timing_per_object: pd.DataFrame  # method, run, shape, seconds
    objects: pd.DataFrame | None     # the prepare stage's objects.csv, where there is one


def read_evaluations(study, runs: Runs, seeds) -> Evaluations:
    """The runs' evaluation outputs in ``study``; a missing one is an error."""
    keys = [(r, "test") for r in runs.names] + [(r, "shift") for r in runs.headline]
    per_view = {key: read_seeds(study, key[0], seeds, key[1]) for key in keys}
    timing = read_output(study.timing)
    protocols = {runs.name(r): read_seeds(study, r, seeds, "test", "protocols") for r in runs.names}
    objects_csv = study.data_reports / "objects.csv"
    objects = pd.read_csv(objects_csv) if objects_csv.is_file() else None
    return Evaluations(per_view=per_view, protocols=protocols, timing=timing,
                       timing_per_object=read_output(study.timing_per_object), objects=objects)
