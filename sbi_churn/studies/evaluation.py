"""The evaluation protocol of paper Section 6: one loop over a grid of configurations.

A configuration is ``(agent, feature set, predictor)``. For each, the levels with telemetry are
split (5-fold cross-validation with a fixed seed, or the *future-levels* split: fit on the first
levels, predict the rest); each predictor is fitted on the features of the whole sequence and
the Human rows of the training levels, then scored on the held-out levels by
:func:`~sbi_churn.studies.scoring.score_predictions`, the scorer the forecast shares:

* ``pass_mse``, ``churn_mse``: mean squared error over the held-out levels;
* for a predictor that gives predictive draws (``supports_draws``, ``predict_draws``, as
  :class:`~sbi_churn.predictors.bayesian.BayesianPopulationPredictor` does): coverage of the
  central 50 % and 90 % intervals (``pass_cov50``, ``pass_cov90``, ...: share of held-out
  levels whose human rate lies inside, from the draws' quantiles) and the CRPS of the draws
  (``pass_crps``, ...); for one with a band and no draws, the coverage of its 90 % band.

:func:`table1` averages the fold scores as the paper's Table 1 (mean and sample sd, ``ddof =
1``, over folds); :func:`table1_markdown` writes it as Markdown. Each finished (configuration,
fold) is cached as one JSON file under ``cache_dir`` keyed by a hash of the configuration, the
predictor's parameters, the split and the data, so an interrupted run resumes where it stopped.
"""

from __future__ import annotations

import hashlib
import json
import re
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import pandas as pd
from sklearn.base import clone
from sklearn.model_selection import KFold

from ..predictors.base import RatePredictor, check_fit_inputs
from ..tables import validate_human
from .scoring import RATES, crps_from_draws, score_predictions

__all__ = [
    "RATES",
    "Config",
    "EvaluationResult",
    "crps_from_draws",
    "evaluate",
    "future_split",
    "kfold_splits",
    "table1",
    "table1_markdown",
]

#: The band of the held-out predictions' ``*_lo``/``*_hi`` columns.
_BAND = 0.9
Split = Literal["cv", "future"]
PredictorSpec = RatePredictor | Callable[[], RatePredictor]


@dataclass(frozen=True)
class Config:
    """One configuration of the grid."""

    agent: str
    feature_set: str
    predictor: str

    @property
    def label(self) -> str:
        """The paper's name, e.g. ``Extended-mcts-drl-myopic-F3P``."""
        return f"{self.predictor.capitalize()}-{self.agent}-{self.feature_set}"


@dataclass
class EvaluationResult:
    """Scores per (configuration, fold) and the held-out predictions.

    ``folds``: one row per (agent, feature_set, predictor, fold) with ``n_test`` and the scores.
    ``predictions``: one row per (configuration, held-out level) with the predicted rates
    (and ``*_lo`` / ``*_hi`` of the 90 % interval for predictors with draws) and the human ones.
    """

    folds: pd.DataFrame
    predictions: pd.DataFrame
    split: str

    def table1(self) -> pd.DataFrame:
        return table1(self.folds)

    def to_markdown(self) -> str:
        return table1_markdown(self.table1())


# ------------------------------------------------------------------------------------------
# Splits


def kfold_splits(
    levels: Sequence[int], n_splits: int = 5, seed: int = 0
) -> list[tuple[np.ndarray, np.ndarray]]:
    """``(train_levels, test_levels)`` of a shuffled K-fold split of the telemetry levels."""
    levels = np.sort(np.asarray(levels))
    if len(levels) < n_splits:
        raise ValueError(f"{len(levels)} levels with telemetry cannot make {n_splits} folds")
    folds = KFold(n_splits=n_splits, shuffle=True, random_state=seed).split(levels)
    return [(levels[train], levels[test]) for train, test in folds]


def future_split(
    levels: Sequence[int], n_levels: int, last_fit_level: int | None = None
) -> list[tuple[np.ndarray, np.ndarray]]:
    """One split: fit on levels ``<= last_fit_level``, predict the later ones.

    ``last_fit_level`` defaults to the paper's 134 of 168 scaled to the ladder:
    ``round(134 / 168 * n_levels)``.
    """
    levels = np.sort(np.asarray(levels))
    cut = round(134 / 168 * n_levels) if last_fit_level is None else last_fit_level
    train, test = levels[levels <= cut], levels[levels > cut]
    if not len(train) or not len(test):
        raise ValueError(f"the future split at level {cut} leaves an empty side")
    return [(train, test)]


# ------------------------------------------------------------------------------------------
# The loop


def _make(spec: PredictorSpec) -> RatePredictor:
    """A fresh, unfitted predictor from an instance (``sklearn.base.clone``) or a factory."""
    if isinstance(spec, RatePredictor):
        return clone(spec)
    return spec()


def _fingerprint(*tables: pd.DataFrame) -> str:
    h = hashlib.sha256()
    for table in tables:
        h.update(pd.util.hash_pandas_object(table, index=True).to_numpy().tobytes())
        h.update(",".join(map(str, table.columns)).encode())
    return h.hexdigest()[:16]


def _cache_path(cache_dir: Path | None, key: dict) -> Path | None:
    if cache_dir is None:
        return None
    digest = hashlib.sha256(json.dumps(key, sort_keys=True, default=str).encode()).hexdigest()
    return (
        cache_dir
        / f"{key['predictor']}-{key['agent']}-{key['feature_set']}"
        / (f"{key['split']}-fold{key['fold']}-{digest[:16]}.json")
    )


def _run_fold(predictor, features, human, train, test) -> tuple[dict, pd.DataFrame]:
    predictor.fit(features, human.loc[train].reset_index())
    truth = human.loc[test]
    table = predictor.predict(features, interval=_BAND)
    draws = predictor.predict_draws(features) if predictor.supports_draws else None
    scores = {"n_test": len(test), **score_predictions(table, truth, draws, interval=_BAND)}
    held = table.loc[test]
    out = pd.DataFrame({"level": test})
    for rate in RATES:
        out[rate] = held[rate].to_numpy()
        out[f"human_{rate}"] = truth[rate].to_numpy()
    for rate in RATES:
        for end in ("lo", "hi") if f"{rate}_lo" in held else ():
            out[f"{rate}_{end}"] = held[f"{rate}_{end}"].to_numpy()
    return scores, out


def evaluate(
    features: Mapping[tuple[str, str], pd.DataFrame],
    human: pd.DataFrame,
    predictors: Mapping[str, PredictorSpec],
    configs: Iterable[tuple[str, str, str]] | None = None,
    *,
    split: Split = "cv",
    n_splits: int = 5,
    seed: int = 0,
    last_fit_level: int | None = None,
    cache_dir: str | Path | None = None,
    progress: bool = False,
) -> EvaluationResult:
    """Score every configuration of the grid on the same splits; one loop, resumable.

    Parameters
    ----------
    features:
        ``(agent, feature_set) -> Features table`` of the whole sequence (as from
        :func:`sbi_churn.features.compute_feature_tables`).
    human:
        The Human table (levels with telemetry).
    predictors:
        ``name -> predictor`` (an unfitted instance, cloned for every fold, or a factory).
    configs:
        ``(agent, feature_set, predictor_name)`` triples; default: every features key with
        every predictor.
    split:
        ``"cv"``: ``n_splits``-fold cross-validation over the telemetry levels (shuffled with
        ``seed``); ``"future"``: fit on levels ``<= last_fit_level``, predict the later ones.
    cache_dir:
        Folder for finished (configuration, fold) results; reused on the next call.
    progress:
        Show a tqdm progress bar.
    """
    human = validate_human(human, source="human").set_index("level").sort_index()
    if configs is None:
        configs = [(a, fs, name) for name in predictors for (a, fs) in features]
    configs = [Config(*c) for c in configs]
    for c in configs:
        if (c.agent, c.feature_set) not in features:
            raise KeyError(f"no features for agent {c.agent!r} and feature set {c.feature_set!r}")
        if c.predictor not in predictors:
            raise KeyError(f"no predictor named {c.predictor!r}")
    cache = Path(cache_dir) if cache_dir is not None else None
    checked = {
        key: check_fit_inputs(table, human.reset_index())[0] for key, table in features.items()
    }
    n_levels = max(len(t) for t in checked.values())
    if split == "cv":
        splits = kfold_splits(human.index.to_numpy(), n_splits, seed)
    elif split == "future":
        splits = future_split(human.index.to_numpy(), n_levels, last_fit_level)
    else:
        raise ValueError(f"unknown split {split!r}; use 'cv' or 'future'")
    human_print = _fingerprint(human)

    jobs = [(c, k) for c in configs for k in range(len(splits))]
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(jobs), desc=f"evaluate ({split})", unit="fold")
    fold_rows, prediction_tables = [], []
    for config, k in jobs:
        train, test = splits[k]
        feats = checked[(config.agent, config.feature_set)]
        predictor = _make(predictors[config.predictor])
        key = {
            **vars(config),
            "params": repr(sorted(predictor.get_params(deep=False).items())),
            "class": type(predictor).__qualname__,
            "split": split,
            "fold": k,
            "test": [int(x) for x in test],
            "data": _fingerprint(feats) + human_print,
        }
        path = _cache_path(cache, key)
        if path is not None and path.is_file():
            stored = json.loads(path.read_text())
            scores = stored["scores"]
            out = pd.DataFrame(stored["predictions"]).astype({"level": "int64"})
        else:
            scores, out = _run_fold(predictor, feats, human, train, test)
            if path is not None:
                path.parent.mkdir(parents=True, exist_ok=True)
                tmp = path.with_suffix(".tmp")
                payload = {"key": key, "scores": scores, "predictions": out.to_dict("list")}
                tmp.write_text(json.dumps(payload, default=float))
                tmp.replace(path)  # atomic: a crash never leaves half a result
        fold_rows.append({**vars(config), "fold": k, **scores})
        prediction_tables.append(out.assign(**vars(config), fold=k))
        if bar is not None:
            bar.update()
    if bar is not None:
        bar.close()
    first = ["agent", "feature_set", "predictor", "fold"]
    predictions = pd.concat(prediction_tables, ignore_index=True)
    predictions = predictions[first + [c for c in predictions.columns if c not in first]]
    return EvaluationResult(folds=pd.DataFrame(fold_rows), predictions=predictions, split=split)


# ------------------------------------------------------------------------------------------
# Table 1


def table1(folds: pd.DataFrame) -> pd.DataFrame:
    """Mean and sd (``ddof = 1``) over folds of every score, one row per configuration."""
    keys = ["predictor", "agent", "feature_set"]
    scores = [c for c in folds.columns if c not in [*keys, "fold", "n_test"]]
    grouped = folds.groupby(keys, sort=False)[scores]
    mean = grouped.mean().add_suffix("_mean")
    std = grouped.std(ddof=1).add_suffix("_std")
    columns = [f"{s}_{stat}" for s in scores for stat in ("mean", "std")]
    out = pd.concat([mean, std], axis=1)[columns].reset_index()
    out.insert(3, "n_folds", folds.groupby(keys, sort=False).size().to_numpy())
    return out


def table1_markdown(table: pd.DataFrame, digits: int = 5) -> str:
    """The paper's Table 1 as Markdown: ``μ=…, σ=…`` per score, best mean in bold.

    "Best" is the lowest mean for MSE and CRPS and the mean closest to the nominal level
    for coverage.
    """
    scores = [c[: -len("_mean")] for c in table.columns if c.endswith("_mean")]
    header = ["Predictor", "Agent", "Features", *[_score_title(s) for s in scores]]
    best = {}
    for s in scores:
        values = table[f"{s}_mean"]
        nominal = _coverage_level(s)
        if nominal is not None:
            values = (values - nominal).abs()
        best[s] = values.idxmin() if values.notna().any() else None
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for i, row in table.iterrows():
        cells = [str(row["predictor"]).capitalize(), str(row["agent"]), str(row["feature_set"])]
        for s in scores:
            mean, std = row[f"{s}_mean"], row[f"{s}_std"]
            if pd.isna(mean):
                cells.append("–")
                continue
            text = f"μ={mean:.{digits}f}"
            if pd.notna(std):
                text += f", σ={std:.{digits}f}"
            cells.append(f"**{text}**" if best[s] == i else text)
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _score_title(score: str) -> str:
    rate, _, kind = score.partition("_")
    nominal = _coverage_level(score)
    name = {"mse": "MSE", "crps": "CRPS"}.get(kind, kind)
    if nominal is not None:
        name = f"{round(nominal * 100)} % coverage"
    return f"{rate.capitalize()} rate {name}"


def _coverage_level(score: str) -> float | None:
    """The nominal probability of a coverage score (``pass_cov90`` -> 0.9), else None."""
    match = re.fullmatch(r"[a-z]+_cov(\d+)", score)
    return int(match.group(1)) / 100 if match else None
