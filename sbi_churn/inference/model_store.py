"""Export a fitted Bayesian population predictor to ArviZ, store it, and rebuild it.

A fitted :class:`~sbi_churn.predictors.bayesian.BayesianPopulationPredictor` is stored in a
folder as four files, each in an open format:

``model.json``
    format version, predictor class and constructor parameters, feature names, chains, and
    the sha256 of ``posterior.nc`` (written last);
``features.csv``
    the fitted sequence's Features table (level + one column per feature);
``human.csv``
    the Human table of the levels with telemetry it was fitted on;
``posterior.nc``
    the ArviZ object of :func:`predictor_to_arviz` (netCDF-4): posterior draws of every site
    by chain, sample stats, posterior predictive, observed data, pointwise log-likelihood.

:func:`save_model` writes the folder as a whole
(:func:`~sbi_churn.tables.output_folder.atomic_folder`): into a temporary
sibling folder, renamed into place when complete, under a lock that refuses a second writer;
so a reader sees the previous fit or the new one, never a mix, and a writer that dies leaves
the previous fit in place. :func:`load_model` checks every file it reads (JSON, format, keys,
checksum, netCDF, tables against the posterior's levels and features) and names in one line
what is wrong. Format 4 (this one); formats 1-3 hold fits of earlier population models (1 and
2 with a pass precision, 3 with a learning rate within a level), which this version's model
cannot replay: they are refused with a line that says to refit.

:func:`load_model` rebuilds the predictor *without refitting*: it hands the stored tables and
draws to the predictor's own ``restore``, which runs every step of ``fit`` but the sampling
(:meth:`~sbi_churn.predictors.bayesian.BayesianPopulationPredictor.restore`). So every fitted
attribute is derived by the same code as in a real fit (standardisation, checks, model
arguments) and nothing here copies the predictor's internals; predictions of the rebuilt
predictor equal the original's.

ArviZ layout of :func:`predictor_to_arviz` (coordinates ``level`` 1..L, ``observed_level`` the
levels with telemetry, ``feature`` the feature names):

* ``posterior``: every sampled and deterministic site (``difficulty_eps``, ``difficulty``,
  ``pass_rate_latent``, ``pass_rate_sq_latent``, ``churn_rate_latent`` over ``level``;
  ``pass_rate_log_density`` over ``observed_level``; ``difficulty_coef`` over ``feature``;
  scalars);
* ``posterior_predictive``: ``pass_rate_obs``, ``churn_rate_obs`` over ``observed_level``
  (ArviZ's convention: the same names and dims as ``observed_data``), and ``pass_rate``,
  ``churn_rate`` over every ``level`` of the sequence, telemetry or not;
* ``observed_data``: the observed *rates* ``pass_rate_obs``, ``churn_rate_obs``;
* ``log_likelihood``: the predictor's pointwise log-likelihood over ``observed_level``.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ..tables.errors import SbiChurnError
from ..tables.io import read_features, read_human, write_table
from ..tables.output_folder import atomic_folder
from . import arviz_compat as azc

__all__ = [
    "FORMAT_VERSION",
    "MODEL_FILES",
    "READABLE_FORMATS",
    "load_model",
    "predictor_to_arviz",
    "save_model",
    "write_model_files",
]

#: Format written: 2 added ``posterior_sha256`` to ``model.json``; 3 is the population model
#: with solved observed difficulties (no pass precision); 4 the model without learning within
#: a level.
FORMAT_VERSION = 4
#: Formats read: fits of earlier population models cannot be replayed by this one.
READABLE_FORMATS = (4,)
#: The earlier models' formats, and what set each model apart.
_OLD_MODEL_FORMATS = {
    1: "with a pass precision",
    2: "with a pass precision",
    3: "with a learning rate within a level",
}
MODEL_FILES = ("model.json", "features.csv", "human.csv", "posterior.nc")
_LEVEL_SITES = (
    "difficulty_eps",
    "difficulty",
    "pass_rate_latent",
    "pass_rate_sq_latent",
    "churn_rate_latent",
)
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
        pass_rate_log_density=["observed_level"],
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


def write_model_files(predictor: Any, folder: str | Path, *, arviz_obj: Any = None) -> Path:
    """Write the four files of a stored fit into ``folder`` as it is, not atomically.

    Meant for a folder no reader sees yet, such as the one :func:`atomic_folder` yields;
    :func:`save_model` is the safe way to store a fit. ``model.json`` is written last and
    records the sha256 of ``posterior.nc``.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    if arviz_obj is None:
        arviz_obj = predictor_to_arviz(predictor)
    names = [str(f) for f in predictor.feature_names_in_]
    features = pd.DataFrame(predictor.features_fit_, columns=names)
    features.insert(0, "level", np.arange(1, len(features) + 1))
    write_table(features, folder / "features.csv")
    human = predictor.observed_.reset_index()
    if "players" in human:
        human["players"] = human["players"].round().astype(int)
    write_table(human, folder / "human.csv")
    azc.save(arviz_obj, folder / "posterior.nc")
    meta = {
        "format": FORMAT_VERSION,
        "class": f"{type(predictor).__module__}.{type(predictor).__qualname__}",
        "params": predictor.get_params(),
        "feature_names": names,
        "num_chains": int(predictor.mcmc_.num_chains),
        "posterior_sha256": _sha256(folder / "posterior.nc"),
    }
    (folder / "model.json").write_text(json.dumps(meta, indent=2) + "\n")
    return folder


def save_model(predictor: Any, directory: str | Path, *, arviz_obj: Any = None) -> Path:
    """Store a fitted predictor in ``directory`` (see the module docstring); returns it.

    ``arviz_obj`` is written as ``posterior.nc``; by default :func:`predictor_to_arviz`.
    The folder is replaced as a whole (:func:`atomic_folder`): readers see the previous fit
    or the new one, never a mix, and a second writer at the same time is refused. Other
    files already in ``directory`` are kept.
    """
    with atomic_folder(directory, owned=MODEL_FILES) as work:
        write_model_files(predictor, work, arviz_obj=arviz_obj)
    return Path(directory)


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def load_model(directory: str | Path) -> Any:
    """Rebuild a predictor stored by :func:`save_model`, without refitting.

    ``directory`` is the folder holding ``model.json`` (e.g. the output folder of
    ``sbi-churn fit``). Every file is checked as it is read: anything missing, unreadable,
    of an unknown format, changed since the fit was stored (the checksum of ``posterior.nc``)
    or disagreeing with the other files raises :class:`~sbi_churn.tables.errors.SbiChurnError`, one
    line naming the file and what is wrong.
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
    meta = _read_meta(directory / "model.json")
    obj = _read_posterior(directory / "posterior.nc", meta)
    post = azc.group(obj, "posterior")
    features, human = _read_tables(directory, meta, obj)

    module_name, _, name = meta["class"].rpartition(".")
    try:
        module = importlib.import_module(module_name)
        cls = getattr(module, name)
    except (ImportError, AttributeError, ValueError) as exc:
        raise _damaged(
            directory / "model.json", f"its class {meta['class']!r} cannot be imported ({exc})"
        ) from exc
    try:
        predictor = cls(**meta["params"])
    except (TypeError, ValueError) as exc:
        raise _damaged(
            directory / "model.json", f"its params do not build a {name} ({exc})"
        ) from exc
    samples = {k: np.asarray(post[k].transpose("chain", "draw", ...).values) for k in post}
    extra = {}
    if "sample_stats" in azc.groups(obj):
        stats = azc.group(obj, "sample_stats")
        extra = {
            numpyro_name: np.asarray(stats[arviz_name].transpose("chain", "draw").values)
            for arviz_name, numpyro_name in _EXTRA_FIELDS.items()
            if arviz_name in stats
        }
    if not callable(getattr(predictor, "restore", None)):
        raise _damaged(
            directory / "model.json",
            f"its class {meta['class']!r} cannot rebuild a stored fit (it has no restore)",
        )
    try:
        predictor.restore(features, human, samples, extra)
    except SbiChurnError as exc:
        raise _damaged(directory, str(exc).rstrip(".")) from exc
    except (KeyError, ValueError, TypeError, IndexError) as exc:
        raise _damaged(
            directory,
            f"the stored posterior does not fit the stored model ({type(exc).__name__}: {exc})",
        ) from exc
    return predictor


def _damaged(where: Path, problem: str) -> SbiChurnError:
    """The one-line error for a stored fit that cannot be used."""
    problem = " ".join(str(problem).split())  # one line, whatever the cause's text held
    return SbiChurnError(
        f"{where}: {problem}; the stored fit is damaged or incomplete: refit it "
        "('sbi-churn fit', or save_model) to store it again"
    )


def _read_meta(path: Path) -> dict:
    """``model.json``, parsed and checked: a JSON object of a known format with every key."""
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise _damaged(path, f"cannot be read ({exc})") from exc
    if not text.strip():
        raise _damaged(path, "is empty")
    try:
        meta = json.loads(text)
    except json.JSONDecodeError as exc:
        raise _damaged(
            path, f"is not valid JSON ({exc.msg} at line {exc.lineno} column {exc.colno})"
        ) from exc
    if not isinstance(meta, dict):
        raise _damaged(path, f"holds a JSON {type(meta).__name__}, not an object")
    if "format" not in meta:
        raise _damaged(path, "has no 'format' key")
    version = meta["format"]
    if isinstance(version, int) and not isinstance(version, bool) and version in _OLD_MODEL_FORMATS:
        raise SbiChurnError(
            f"{path}: format {version} holds a fit of an earlier population model "
            f"({_OLD_MODEL_FORMATS[version]}), which this sbi-churn cannot replay: refit with "
            "this version"
        )
    if version not in READABLE_FORMATS or isinstance(version, bool):
        known = ", ".join(str(v) for v in READABLE_FORMATS)
        raise SbiChurnError(
            f"{path}: format {version!r} is not one this sbi-churn reads ({known}); it was "
            "stored by another version of sbi-churn: refit with this version, or use that one"
        )
    expected = {
        "class": str,
        "params": dict,
        "feature_names": list,
        "num_chains": int,
        "posterior_sha256": str,
    }
    for key, kind in expected.items():
        if key not in meta:
            raise _damaged(path, f"has no {key!r} key")
        if not isinstance(meta[key], kind) or isinstance(meta[key], bool):
            raise _damaged(
                path, f"its {key!r} is a {type(meta[key]).__name__}, not a {kind.__name__}"
            )
    if not all(isinstance(f, str) for f in meta["feature_names"]):
        raise _damaged(path, "its 'feature_names' are not all strings")
    return meta


def _read_posterior(path: Path, meta: dict) -> Any:
    """``posterior.nc``: its checksum against ``model.json``, read, with the groups and
    coordinates a stored fit has."""
    expected = meta.get("posterior_sha256")
    if expected is not None and _sha256(path) != expected:
        raise _damaged(
            path,
            "does not match model.json (its sha256 differs from the one stored with the fit): "
            "the file was changed or replaced after the fit was stored, or the folder is being "
            "rewritten right now (then try again when that is done)",
        )
    try:
        obj = azc.load(path)
    except Exception as exc:
        # h5py, h5netcdf and xarray each raise their own types for a damaged file; any of
        # them means the same thing here.
        raise _damaged(path, f"could not be read as netCDF ({type(exc).__name__}: {exc})") from exc
    if "posterior" not in azc.groups(obj):
        raise _damaged(path, "has no 'posterior' group")
    post = azc.group(obj, "posterior")
    for coord in ("chain", "draw", "level", "feature"):
        if coord not in post.coords:
            raise _damaged(path, f"its posterior has no {coord!r} coordinate")
    if post.sizes["chain"] != meta["num_chains"]:
        raise _damaged(
            path,
            f"its posterior has {post.sizes['chain']} chains but model.json says "
            f"{meta['num_chains']}",
        )
    stored = list(meta["feature_names"])
    features = [str(f) for f in post["feature"].values]
    if features[: len(stored)] != stored:
        raise _damaged(
            path,
            f"its posterior's features {features} are not model.json's feature_names {stored}",
        )
    return obj


def _read_tables(directory: Path, meta: dict, obj: Any) -> tuple[pd.DataFrame, pd.DataFrame]:
    """``features.csv`` and ``human.csv``, read and checked against the posterior's levels
    and model.json's feature names."""
    n_levels = int(azc.group(obj, "posterior").sizes["level"])
    path = directory / "features.csv"
    features = read_features(path)
    columns = [str(c) for c in features.columns if c != "level"]
    if columns != list(meta["feature_names"]):
        raise _damaged(
            path,
            f"its feature columns {columns} are not model.json's feature_names "
            f"{meta['feature_names']}",
        )
    if len(features) != n_levels:
        raise _damaged(
            path, f"has {len(features)} levels but the posterior in posterior.nc has {n_levels}"
        )
    path = directory / "human.csv"
    human = read_human(path, n_levels=n_levels)
    levels = sorted(int(v) for v in human["level"])
    observed = _observed_levels(obj)
    if observed is not None and levels != observed:
        raise _damaged(
            path,
            f"has telemetry of levels {_span(levels)} but the posterior was fitted on levels "
            f"{_span(observed)}",
        )
    return features, human


def _observed_levels(obj: Any) -> list[int] | None:
    """The levels with telemetry the posterior was fitted on (coordinate ``observed_level``
    of the observed data, else of any group); None if no group has it."""
    names = azc.groups(obj)
    for name in ["observed_data", *names]:
        if name in names and "observed_level" in azc.group(obj, name).coords:
            return sorted(int(v) for v in azc.group(obj, name)["observed_level"].values)
    return None


def _span(levels: list[int]) -> str:
    """``1-8`` for a contiguous run, else the list (shortened)."""
    if levels and levels == list(range(levels[0], levels[-1] + 1)):
        return f"{levels[0]}-{levels[-1]}" if len(levels) > 1 else str(levels[0])
    return str(levels if len(levels) <= 10 else [*levels[:10], "..."])
