"""The evaluation protocol of paper Section 6: one loop over a grid of configurations.

A configuration is ``(agent, feature set, predictor)``. For each, the levels with telemetry are
split (5-fold cross-validation with a fixed seed, or the *future-levels* split: fit on the first
levels, predict the rest); each predictor is fitted on the features of the whole sequence and
the Human rows of the training levels, then scored on the held-out levels:

* ``pass_mse``, ``churn_mse``: mean squared error over the held-out levels;
* for a predictor that returns posterior draws (``predict(features, return_draws=True)``, as
  :class:`~sbi_churn.predictors.bayesian.BayesianPopulationPredictor` does): coverage of the
  central 50 % and 90 % intervals (share of held-out levels whose human rate lies inside, from
  the draws' quantiles) and the CRPS of the draws,
  ``CRPS(F, y) = E|X - y| - E|X - X'| / 2`` with ``X, X' ~ F`` independent, estimated from the
  ``n`` draws as ``mean_i |x_i - y| - sum_ij |x_i - x_j| / (2 n^2)``.

:func:`table1` averages the fold scores as the paper's Table 1 (mean and sample sd, ``ddof =
1``, over folds); :func:`table1_markdown` writes it as Markdown. Each finished (configuration,
fold) is cached as one JSON file under ``cache_dir`` keyed by a hash of the configuration, the
predictor's parameters, the split and the data, so an interrupted run resumes where it stopped.
"""

from __future__ import annotations

import hashlib
import inspect
import json
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import pandas as pd
from sklearn.model_selection import KFold

from ..predictors.base import RatePredictor, check_fit_inputs
from ..tables import validate_human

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

RATES = ("pass_rate", "churn_rate")
_SHORT = {"pass_rate": "pass", "churn_rate": "churn"}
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
# Scores


def crps_from_draws(draws: np.ndarray, observed: np.ndarray) -> np.ndarray:
    """CRPS of each column's draws ``(n_draws, n_levels)`` against ``observed`` ``(n_levels,)``.

    ``mean_i |x_i - y| - (1 / n^2) sum_i (2 i - n - 1) x_(i)`` with ``x_(i)`` sorted, which is
    the energy form ``E|X - y| - E|X - X'| / 2`` of the empirical distribution of the draws.
    Lower is better; for a point forecast it reduces to the absolute error.
    """
    draws = np.asarray(draws, dtype=float)
    n = draws.shape[0]
    first = np.abs(draws - observed[None, :]).mean(axis=0)
    weights = (2 * np.arange(1, n + 1) - n - 1)[:, None]
    spread = (weights * np.sort(draws, axis=0)).sum(axis=0) / n**2
    return first - spread


def _draw_scores(draws: Mapping[str, np.ndarray], human: pd.DataFrame, idx: np.ndarray) -> dict:
    scores = {}
    for rate in RATES:
        d = np.asarray(draws[rate])[:, idx]
        y = human[rate].to_numpy()
        for prob in (0.5, 0.9):
            lo, hi = np.quantile(d, [(1 - prob) / 2, (1 + prob) / 2], axis=0)
            scores[f"{_SHORT[rate]}_cov{round(prob * 100)}"] = float(np.mean((y >= lo) & (y <= hi)))
        scores[f"{_SHORT[rate]}_crps"] = float(crps_from_draws(d, y).mean())
    return scores


def _gives_draws(predictor: RatePredictor) -> bool:
    for method in ("predict", "_predict"):
        fn = getattr(predictor, method, None)
        if fn is not None and "return_draws" in inspect.signature(fn).parameters:
            return True
    return False


# ------------------------------------------------------------------------------------------
# The loop


def _make(spec: PredictorSpec) -> RatePredictor:
    """A fresh, unfitted predictor from an instance (cloned by its parameters) or a factory."""
    if isinstance(spec, RatePredictor):
        return type(spec)(**spec.get_params())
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
    if _gives_draws(predictor):
        table, draws = predictor.predict(features, return_draws=True)
    else:
        table, draws = predictor.predict(features), None
    table = table.loc[test]
    scores: dict = {"n_test": len(test)}
    for rate in RATES:
        scores[f"{_SHORT[rate]}_mse"] = float(np.mean((table[rate] - truth[rate]) ** 2))
    out = pd.DataFrame({"level": test})
    for rate in RATES:
        out[rate] = table[rate].to_numpy()
        out[f"human_{rate}"] = truth[rate].to_numpy()
    if draws is not None:
        idx = features.index.get_indexer(test)
        scores.update(_draw_scores(draws, truth, idx))
        for rate in RATES:
            d = np.asarray(draws[rate])[:, idx]
            out[f"{rate}_lo"], out[f"{rate}_hi"] = np.quantile(d, [0.05, 0.95], axis=0)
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
            "params": repr(sorted(predictor.get_params().items())),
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
        if s.endswith(("cov50", "cov90")):
            values = (values - int(s[-2:]) / 100).abs()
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
    name = {"mse": "MSE", "crps": "CRPS", "cov50": "50 % coverage", "cov90": "90 % coverage"}
    return f"{rate.capitalize()} rate {name.get(kind, kind)}"
