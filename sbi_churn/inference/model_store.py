"""Export a fitted Bayesian population predictor to ArviZ, store it, and rebuild it.

A fitted :class:`~sbi_churn.predictors.bayesian.BayesianPopulationPredictor` is stored in a
folder as four files, each in an open format:

``model.json``
    format version, predictor class and constructor parameters, feature names, chains;
``features.csv``
    the fitted sequence's Features table (level + one column per feature);
``human.csv``
    the Human table of the levels with telemetry it was fitted on;
``posterior.nc``
    the ArviZ object of :func:`predictor_to_arviz` (netCDF-4): posterior draws of every site
    by chain, sample stats, posterior predictive, observed data, pointwise log-likelihood.

:func:`load_model` rebuilds the predictor *without refitting*: it runs the predictor's own
``fit`` on the stored tables with NumPyro's ``MCMC`` replaced, for that call only, by a
stand-in whose ``run`` replays the stored draws. So every fitted attribute is derived by the
same code as in a real fit (standardisation, checks, model arguments) and nothing here copies
the predictor's internals; predictions of the rebuilt predictor equal the original's.

ArviZ layout of :func:`predictor_to_arviz` (coordinates ``level`` 1..L, ``observed_level`` the
levels with telemetry, ``feature`` the feature names):

* ``posterior``: every sampled and deterministic site (``difficulty_eps``, ``difficulty``,
  ``pass_rate_latent``, ``churn_rate_latent`` over ``level``; ``difficulty_coef`` over
  ``feature``; scalars);
* ``posterior_predictive``: ``pass_rate_obs``, ``churn_rate_obs`` over ``observed_level``
  (ArviZ's convention: the same names and dims as ``observed_data``), and ``pass_rate``,
  ``churn_rate`` over every ``level`` of the sequence, telemetry or not;
* ``observed_data``: the observed *rates* ``pass_rate_obs``, ``churn_rate_obs``;
* ``log_likelihood``: the predictor's pointwise log-likelihood over ``observed_level``.
"""

from __future__ import annotations

import json
from contextlib import ExitStack, contextmanager
from pathlib import Path
from typing import Any
from unittest import mock

import numpy as np
import pandas as pd

from ..tables.errors import SbiChurnError
from ..tables.io import read_features, read_human, write_table
from . import arviz_compat as azc

__all__ = ["FORMAT_VERSION", "MODEL_FILES", "load_model", "predictor_to_arviz", "save_model"]

FORMAT_VERSION = 1
MODEL_FILES = ("model.json", "features.csv", "human.csv", "posterior.nc")
_LEVEL_SITES = ("difficulty_eps", "difficulty", "pass_rate_latent", "churn_rate_latent")
# ArviZ's names for NumPyro's extra fields, back to NumPyro's.
_EXTRA_FIELDS = {"diverging": "diverging", "n_steps": "num_steps", "energy": "energy"}


def _coords_dims(predictor: Any) -> tuple[dict, dict]:
    n_levels = len(predictor.features_fit_)
    coords = {
        "level": np.arange(1, n_levels + 1),
        "observed_level": np.asarray(predictor.observed_levels_, dtype=int),
        "feature": list(predictor.coefficient_names_),
    }
    dims = {name: ["level"] for name in (*_LEVEL_SITES, "pass_rate", "churn_rate")}
    dims.update(
        difficulty_coef=["feature"],
        pass_rate_obs=["observed_level"],
        churn_rate_obs=["observed_level"],
    )
    return coords, dims


def predictor_to_arviz(predictor: Any) -> Any:
    """The fitted predictor's ArviZ object (``InferenceData`` on 0.x, ``DataTree`` on 1.x)."""
    coords, dims = _coords_dims(predictor)
    draws = predictor.posterior_predictive()  # (n_chains, n_draws, L) per site
    at_obs = coords["observed_level"] - 1
    posterior_predictive = {
        "pass_rate_obs": draws["pass_rate_obs"][..., at_obs],
        "churn_rate_obs": draws["churn_rate_obs"][..., at_obs],
        "pass_rate": draws["pass_rate_obs"],
        "churn_rate": draws["churn_rate_obs"],
    }
    observed = {
        "pass_rate_obs": predictor.observed_["pass_rate"].to_numpy(dtype=float),
        "churn_rate_obs": predictor.observed_["churn_rate"].to_numpy(dtype=float),
    }
    stats = predictor.sample_stats_
    sample_stats = {
        arviz_name: stats[numpyro_name]
        for arviz_name, numpyro_name in _EXTRA_FIELDS.items()
        if numpyro_name in stats
    }
    return azc.from_draws(
        predictor.draws_,
        sample_stats=sample_stats,
        posterior_predictive=posterior_predictive,
        observed=observed,
        log_likelihood=predictor.log_likelihood(),
        coords=coords,
        dims=dims,
    )


def save_model(predictor: Any, directory: str | Path, *, arviz_obj: Any = None) -> Path:
    """Store a fitted predictor in ``directory`` (see the module docstring); returns it.

    ``arviz_obj`` is written as ``posterior.nc``; by default :func:`predictor_to_arviz`.
    """
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    if arviz_obj is None:
        arviz_obj = predictor_to_arviz(predictor)
    names = [str(f) for f in predictor.feature_names_in_]
    features = pd.DataFrame(predictor.features_fit_, columns=names)
    features.insert(0, "level", np.arange(1, len(features) + 1))
    write_table(features, directory / "features.csv")
    human = predictor.observed_.reset_index()
    if "players" in human:
        human["players"] = human["players"].round().astype(int)
    write_table(human, directory / "human.csv")
    azc.save(arviz_obj, directory / "posterior.nc")
    meta = {
        "format": FORMAT_VERSION,
        "class": f"{type(predictor).__module__}.{type(predictor).__qualname__}",
        "params": _stored_params(predictor),
        "feature_names": names,
        "num_chains": int(predictor.mcmc_.num_chains),
    }
    (directory / "model.json").write_text(json.dumps(meta, indent=2) + "\n")
    return directory


def _stored_params(predictor: Any) -> dict:
    """Constructor parameters that rebuild this fit: a ``kappa_0`` or residual centre the fit
    chose from the data (``scale_precision="pilot"``, ``residual_centre="pilot"``) is stored as
    the numbers it chose, so loading replays the same model without a pilot run."""
    params = predictor.get_params()
    if "scale_precision" in params and getattr(predictor, "scale_precision_", None) is not None:
        params["scale_precision"] = float(predictor.scale_precision_)
    if "residual_centre" in params and getattr(predictor, "residual_centre_", None) is not None:
        params["residual_centre"] = predictor.residual_centre_.to_dict()
    return params


class _ReplayMCMC:
    """Stands in for ``numpyro.infer.MCMC``: ``run`` samples nothing, the draws are stored."""

    def __init__(self, samples: dict, extra: dict, kernel: Any = None, **settings: Any) -> None:
        self._samples, self._extra = samples, extra
        self.sampler = kernel
        self.num_warmup = settings.get("num_warmup")
        self.num_samples = settings.get("num_samples")
        self.num_chains = settings.get("num_chains", 1)
        self.chain_method = settings.get("chain_method", "sequential")

    def run(self, rng_key: Any, *args: Any, extra_fields: Any = (), **kwargs: Any) -> None:
        self._args, self._kwargs = args, kwargs
        shapes = {v.shape[:2] for v in self._samples.values()}
        if shapes != {(self.num_chains, self.num_samples)}:
            raise SbiChurnError(
                f"the stored posterior has draws {sorted(shapes)} (chains, draws) but the "
                f"stored settings say {self.num_chains} chains x {self.num_samples} draws"
            )

    @staticmethod
    def _flatten(arrays: dict, group_by_chain: bool) -> dict:
        if group_by_chain:
            return dict(arrays)
        return {k: v.reshape(-1, *v.shape[2:]) for k, v in arrays.items()}

    def get_samples(self, group_by_chain: bool = False) -> dict:
        return self._flatten(self._samples, group_by_chain)

    def get_extra_fields(self, group_by_chain: bool = False) -> dict:
        return self._flatten(self._extra, group_by_chain)


@contextmanager
def _replaying(samples: dict, extra: dict, predictor_module: Any):
    import numpyro.infer

    def factory(kernel: Any = None, **settings: Any) -> _ReplayMCMC:
        return _ReplayMCMC(samples, extra, kernel, **settings)

    with ExitStack() as stack:
        stack.enter_context(mock.patch.object(numpyro.infer, "MCMC", factory))
        # Also where the predictor's module imported the name at its top, if it did.
        if hasattr(predictor_module, "MCMC"):
            stack.enter_context(mock.patch.object(predictor_module, "MCMC", factory))
        yield


def load_model(directory: str | Path) -> Any:
    """Rebuild a predictor stored by :func:`save_model`, without refitting.

    ``directory`` is the folder holding ``model.json`` (e.g. the output folder of
    ``sbi-churn fit``). Raises :class:`~sbi_churn.errors.SbiChurnError` naming what is missing.
    """
    import importlib

    directory = Path(directory)
    if not directory.is_dir():
        raise SbiChurnError(
            f"{directory}: no such folder; point at the output folder of 'sbi-churn fit'"
        )
    missing = [name for name in MODEL_FILES if not (directory / name).is_file()]
    if missing:
        raise SbiChurnError(
            f"{directory}: not a stored model ({', '.join(missing)} missing); point at the "
            "output folder of 'sbi-churn fit'"
        )
    meta = json.loads((directory / "model.json").read_text())
    if meta.get("format") != FORMAT_VERSION:
        raise SbiChurnError(
            f"{directory / 'model.json'}: format {meta.get('format')!r} is not the supported "
            f"format {FORMAT_VERSION}; refit with this version of sbi-churn"
        )
    module_name, _, name = meta["class"].rpartition(".")
    module = importlib.import_module(module_name)
    cls = getattr(module, name)
    predictor = cls(**meta["params"])
    obj = azc.load(directory / "posterior.nc")
    post = azc.group(obj, "posterior")
    samples = {k: np.asarray(post[k].transpose("chain", "draw", ...).values) for k in post}
    extra = {}
    if "sample_stats" in azc.groups(obj):
        stats = azc.group(obj, "sample_stats")
        extra = {
            numpyro_name: np.asarray(stats[arviz_name].transpose("chain", "draw").values)
            for arviz_name, numpyro_name in _EXTRA_FIELDS.items()
            if arviz_name in stats
        }
    features = read_features(directory / "features.csv")
    human = read_human(directory / "human.csv")
    with _replaying(samples, extra, module):
        predictor.fit(features, human)
    return predictor
