"""One small door to ArviZ, whichever ArviZ is installed.

Two ArviZ stacks are in use: ArviZ 0.x keeps results in an ``InferenceData`` (a bag of
``xarray.Dataset`` groups), ArviZ >= 1 in an ``xarray.DataTree`` (the package is split into
``arviz_base``, ``arviz_stats``, ``arviz_plots``; ``hdi_prob`` became ``ci_prob``, intervals
default to ETI 0.89, ``from_numpyro`` no longer adds the log-likelihood by default, and the
results of ``loo`` and ``bfmi`` changed shape). The rest of the package talks to this module
only, and this module gives the same answers on both:

* :func:`to_arviz` turns a fitted NumPyro ``MCMC`` (plus posterior predictive draws, observed
  data and pointwise log-likelihoods) into the stack's object, with the groups ``posterior``,
  ``sample_stats``, ``posterior_predictive``, ``observed_data``, ``log_likelihood``;
* :func:`save` / :func:`load` write and read it as netCDF-4 (HDF5, through ``h5netcdf``);
  :func:`load` reads each group with plain xarray, so a file written by either stack loads on
  either;
* :func:`group` returns one group as an ``xarray.Dataset``;
* :func:`summary` (mean, sd, equal-tailed interval, R-hat, bulk and tail ESS, MCSE),
  :func:`loo` (PSIS-LOO with Pareto-k), :func:`divergences`, :func:`bfmi` and
  :func:`interval` return plain numpy / pandas objects with the same names on both stacks.

Arrays of draws are laid out ``(chain, draw, *event)``; arrays with one leading sample axis
``(chain * draw, *event)`` (what ``numpyro.infer.Predictive`` returns) are reshaped chain-major.

Why one module of some 440 lines, not one for the data and one for the statistics: its one job
is the boundary between the two stacks, and the differences between them cut across both
halves (the statistics rebuild stack objects to hand to ArviZ, and their results changed shape
from 0.x to 1.x), so one version test (:data:`ARVIZ_MAJOR`) and one import guard serve both;
the callers import one door whichever half they use. The module reads top to bottom:
building, groups, files, then the statistics.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import xarray as xr

with warnings.catch_warnings():
    # ArviZ 0.23 announces its own 1.0 refactor on import; the warning is for ArviZ's users,
    # and this module is the part of sbi_churn that already handles both sides of it.
    warnings.filterwarnings("ignore", message=".*ArviZ is undergoing a major refactor.*")
    import arviz as az

__all__ = [
    "ARVIZ_MAJOR",
    "GROUPS",
    "LooResult",
    "bfmi",
    "divergences",
    "entry_labels",
    "from_draws",
    "group",
    "groups",
    "interval",
    "load",
    "loo",
    "save",
    "summary",
    "to_arviz",
]

#: Major version of the installed ArviZ: 0 (InferenceData) or 1 and later (DataTree).
ARVIZ_MAJOR: int = int(az.__version__.split(".")[0])
SAMPLE_DIMS = ("chain", "draw")
#: The groups :func:`to_arviz` can write, in ArviZ's order.
GROUPS = ("posterior", "posterior_predictive", "log_likelihood", "sample_stats", "observed_data")

ArrayDict = Mapping[str, Any]


def _bind_numpyro_initialization() -> None:
    """Make ``numpyro.infer.initialization`` an attribute of ``numpyro.infer``.

    arviz_base (1.x) loads numpyro lazily and then reads ``numpyro.infer.initialization``;
    when arviz_base was imported before numpyro, the submodule is imported but never bound
    as an attribute of its package, and ``from_numpyro`` fails with an AttributeError.
    """
    import importlib

    import numpyro.infer

    if not hasattr(numpyro.infer, "initialization"):
        numpyro.infer.initialization = importlib.import_module("numpyro.infer.initialization")


def to_arviz(
    mcmc: Any,
    *,
    posterior_predictive: ArrayDict | None = None,
    observed: ArrayDict | None = None,
    log_likelihood: ArrayDict | bool | None = None,
    coords: Mapping[str, Sequence[Any]] | None = None,
    dims: Mapping[str, Sequence[str]] | None = None,
) -> Any:
    """Export a fitted NumPyro MCMC to ArviZ: ``InferenceData`` on 0.x, ``DataTree`` on 1.x.

    Parameters
    ----------
    mcmc:
        A ``numpyro.infer.MCMC`` after ``run``. Its samples become ``posterior`` (latent and
        deterministic sites), its extra fields ``sample_stats`` (``diverging``, and ``energy``
        when the run recorded it with ``extra_fields=("diverging", "energy")``: BFMI needs it).
    posterior_predictive:
        Site name -> draws, ``(chain, draw, *event)`` or ``(chain * draw, *event)``.
    observed:
        Site name -> observed values ``(*event)``. Replaces what NumPyro recorded as the
        observed sites' values (so masked or subset observations can be given as they are).
    log_likelihood:
        Site name -> pointwise log-likelihood draws, shaped like posterior predictive draws.
        ``None`` (default) or ``True``: computed by NumPyro from the model's observed sites, on
        both stacks; ``False``: no ``log_likelihood`` group.
    coords, dims:
        xarray coordinates (``{"level": [1, ..., L]}``) and each variable's event dims
        (``{"difficulty_eps": ["level"], "pass_rate_obs": ["level"]}``).
    """
    coords = {k: np.asarray(v) for k, v in (coords or {}).items()}
    dims = {k: list(v) for k, v in (dims or {}).items()}
    compute_ll = log_likelihood is None or log_likelihood is True
    _bind_numpyro_initialization()

    with warnings.catch_warnings():
        # Both stacks warn when a coordinate is unused by a site; that is not a user problem.
        warnings.simplefilter("ignore", UserWarning)
        base = az.from_numpyro(mcmc, log_likelihood=compute_ll, coords=coords, dims=dims)
    parts = {name: group(base, name) for name in groups(base)}
    n_chains = parts["posterior"].sizes["chain"]
    if posterior_predictive is not None:
        parts["posterior_predictive"] = _draws_dataset(posterior_predictive, n_chains, coords, dims)
    if isinstance(log_likelihood, Mapping):
        parts["log_likelihood"] = _draws_dataset(log_likelihood, n_chains, coords, dims)
    elif log_likelihood is False:
        parts.pop("log_likelihood", None)
    if observed is not None:
        parts["observed_data"] = _dataset(observed, (), coords, dims)
    return _assemble(parts)


def from_draws(
    posterior: ArrayDict,
    *,
    sample_stats: ArrayDict | None = None,
    posterior_predictive: ArrayDict | None = None,
    observed: ArrayDict | None = None,
    log_likelihood: ArrayDict | None = None,
    coords: Mapping[str, Sequence[Any]] | None = None,
    dims: Mapping[str, Sequence[str]] | None = None,
    n_chains: int | None = None,
) -> Any:
    """Build the stack's ArviZ object from arrays of draws (no MCMC object needed).

    Every draws array is ``(chain, draw, *event)``, or ``(chain * draw, *event)`` when
    ``n_chains`` is given; ``observed`` arrays are ``(*event)``. Used to rebuild a stored
    posterior and to make objects with known pathologies in tests.
    """
    coords = {k: np.asarray(v) for k, v in (coords or {}).items()}
    dims = {k: list(v) for k, v in (dims or {}).items()}
    if n_chains is None:
        n_chains = int(np.shape(next(iter(posterior.values())))[0])
    parts = {"posterior": _draws_dataset(posterior, n_chains, coords, dims)}
    for name, arrays in (
        ("sample_stats", sample_stats),
        ("posterior_predictive", posterior_predictive),
        ("log_likelihood", log_likelihood),
    ):
        if arrays is not None:
            parts[name] = _draws_dataset(arrays, n_chains, coords, dims)
    if observed is not None:
        parts["observed_data"] = _dataset(observed, (), coords, dims)
    return _assemble(parts)


def _draws_dataset(
    arrays: ArrayDict, n_chains: int, coords: Mapping[str, Any], dims: Mapping[str, list[str]]
) -> xr.Dataset:
    """Dataset of draws; a leading ``(chain * draw)`` axis is split chain-major."""
    shaped = {}
    for name, values in arrays.items():
        values = np.asarray(values)
        event_rank = len(dims.get(name, [])) or None
        has_chain_axis = values.ndim >= 2 and values.shape[0] == n_chains
        if event_rank is not None:
            has_chain_axis = values.ndim == event_rank + 2
        if not has_chain_axis:
            if values.shape[0] % n_chains:
                raise ValueError(
                    f"{name}: {values.shape[0]} draws cannot be split into {n_chains} chains"
                )
            values = values.reshape(n_chains, -1, *values.shape[1:])
        shaped[name] = values
    return _dataset(shaped, SAMPLE_DIMS, coords, dims)


def _dataset(
    arrays: ArrayDict,
    lead: tuple[str, ...],
    coords: Mapping[str, Any],
    dims: Mapping[str, list[str]],
) -> xr.Dataset:
    variables = {}
    for name, values in arrays.items():
        values = np.asarray(values)
        event = list(dims.get(name, []))
        n_event = values.ndim - len(lead)
        # Unnamed trailing axes get ArviZ's own naming, name_dim_0, name_dim_1, ...
        event += [f"{name}_dim_{i}" for i in range(len(event), n_event)]
        var_dims = [*lead, *event[:n_event]]
        var_coords = {d: coords[d] for d in var_dims if d in coords}
        for d in lead:
            var_coords.setdefault(d, np.arange(values.shape[var_dims.index(d)]))
        variables[name] = xr.DataArray(values, dims=var_dims, coords=var_coords)
    return xr.Dataset(variables)


def _assemble(parts: Mapping[str, xr.Dataset]) -> Any:
    ordered = {g: parts[g] for g in GROUPS if g in parts}
    ordered.update({g: ds for g, ds in parts.items() if g not in ordered})
    if ARVIZ_MAJOR == 0:
        return az.InferenceData(**ordered, warn_on_custom_groups=False)
    return xr.DataTree.from_dict({f"/{g}": ds for g, ds in ordered.items()})


def groups(obj: Any) -> list[str]:
    """Names of the groups of an ArviZ object (either stack)."""
    if isinstance(obj, xr.DataTree):
        return list(obj.children)
    return list(obj.groups())


def group(obj: Any, name: str) -> xr.Dataset:
    """One group of an ArviZ object as an ``xarray.Dataset``; KeyError if it is absent."""
    if name not in groups(obj):
        raise KeyError(f"the ArviZ object has no {name!r} group (it has {groups(obj)})")
    node = obj[name]
    return node.to_dataset() if isinstance(node, xr.DataTree) else node


def save(obj: Any, path: str | Path) -> Path:
    """Write an ArviZ object to a netCDF-4 file (one HDF5 group per ArviZ group)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # Same call on both stacks; h5netcdf rather than netCDF4, which 1.x environments often lack.
    obj.to_netcdf(str(path), engine="h5netcdf")
    return path


def load(path: str | Path) -> Any:
    """Read a netCDF file written by :func:`save` (on either stack) into memory."""
    import h5netcdf

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such posterior file")
    with h5netcdf.File(path, "r") as handle:
        names = list(handle.groups)
    parts = {}
    for name in names:
        # Eager load so no file handle stays open behind the returned object.
        with xr.open_dataset(path, group=name, engine="h5netcdf") as ds:
            parts[name] = ds.load()
    return _assemble(parts)


def interval(draws: Any, prob: float = 0.9, axis: int | tuple[int, ...] = 0):
    """Equal-tailed interval of ``draws`` along ``axis``: the ``(1 - prob)/2`` and
    ``(1 + prob)/2`` quantiles, as ``(lo, hi)`` arrays.

    Equal-tailed (not HDI) because it is invariant under the logit map between rates and
    their linear predictors, it is ArviZ 1.x's default kind, and coverage checks of the
    evaluation harness assume it.
    """
    if not 0 < prob < 1:
        raise ValueError(f"interval probability must be in (0, 1), got {prob}")
    draws = np.asarray(draws, dtype=float)
    lo, hi = np.quantile(draws, [(1 - prob) / 2, (1 + prob) / 2], axis=axis)
    return lo, hi


def _posterior(obj: Any, var_names: Sequence[str] | None) -> xr.Dataset:
    post = group(obj, "posterior")
    if var_names is not None:
        missing = [v for v in var_names if v not in post.data_vars]
        if missing:
            raise KeyError(f"posterior has no variable {missing[0]!r}")
        post = post[list(var_names)]
    return post


def summary(obj: Any, var_names: Sequence[str] | None = None, prob: float = 0.9) -> pd.DataFrame:
    """Per-parameter posterior summary and convergence diagnostics.

    One row per scalar entry, labelled like ArviZ (``mu``, ``difficulty_eps[17]``); columns
    ``mean``, ``sd``, ``lo``, ``hi`` (equal-tailed ``prob`` interval), ``mcse_mean``,
    ``ess_bulk``, ``ess_tail`` (rank-normalised ESS, Vehtari et al. 2021) and ``r_hat``
    (rank-normalised split R-hat), all floats, with the same names on both stacks. Extra
    columns ``variable`` and ``position`` give the site name and the coordinate label.
    """
    post = _posterior(obj, var_names)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # constant draws give NaN ESS / R-hat
        stats = {
            "r_hat": az.rhat(post, method="rank"),
            "ess_bulk": az.ess(post, method="bulk"),
            "ess_tail": az.ess(post, method="tail"),
            "mcse_mean": az.mcse(post, method="mean"),
        }
    lo, hi = (1 - prob) / 2, (1 + prob) / 2
    rows = []
    for name, da in post.data_vars.items():
        flat = da.stack(_entry=[d for d in da.dims if d not in SAMPLE_DIMS]) if da.ndim > 2 else da
        values = np.asarray(flat.transpose(*SAMPLE_DIMS, ...).values, dtype=float)
        values = values.reshape(values.shape[0] * values.shape[1], -1)
        labels = entry_labels(da)
        diag = {
            k: np.atleast_1d(np.asarray(v[name].values, dtype=float)).ravel()
            for k, v in stats.items()
        }
        qlo, qhi = np.quantile(values, [lo, hi], axis=0)
        for i, (label, position) in enumerate(labels):
            rows.append(
                {
                    "label": label,
                    "variable": name,
                    "position": position,
                    "mean": values[:, i].mean(),
                    "sd": values[:, i].std(ddof=1),
                    "lo": qlo[i],
                    "hi": qhi[i],
                    **{k: v[i] for k, v in diag.items()},
                }
            )
    table = pd.DataFrame(rows).set_index("label")
    table.index.name = None
    columns = ["mean", "sd", "lo", "hi", "mcse_mean", "ess_bulk", "ess_tail", "r_hat"]
    return table[[*columns, "variable", "position"]]


def entry_labels(da: xr.DataArray) -> list[tuple[str, str]]:
    """ArviZ-style labels ``name[c1, c2]`` in C order of the event dims."""
    event = [d for d in da.dims if d not in SAMPLE_DIMS]
    if not event:
        return [(str(da.name), "")]
    axes = [
        [str(v) for v in da.coords[d].values]
        if d in da.coords
        else [str(i) for i in range(da.sizes[d])]
        for d in event
    ]
    grid = np.array(np.meshgrid(*axes, indexing="ij")).reshape(len(axes), -1).T
    return [(f"{da.name}[{', '.join(p)}]", ", ".join(p)) for p in grid]


@dataclass(frozen=True)
class LooResult:
    """PSIS-LOO of one (or a joint) pointwise log-likelihood.

    ``elpd`` is the expected log pointwise predictive density sum_i log p(y_i | y_-i), ``se``
    its standard error, ``p_loo`` the effective number of parameters, ``pareto_k`` the Pareto
    shape of each observation's importance weights (indexed by observation label), and
    ``good_k`` ArviZ's sample-size-dependent threshold min(1 - 1/log10(S), 0.7).
    """

    var_name: str
    elpd: float
    se: float
    p_loo: float
    pareto_k: pd.Series
    good_k: float
    n_samples: int

    def k_counts(self, threshold: float = 0.7) -> dict[str, int]:
        """How many observations have k <= threshold (good), in (threshold, 1], and > 1."""
        k = self.pareto_k.to_numpy()
        return {
            f"k <= {threshold:g}": int(np.sum(k <= threshold)),
            f"{threshold:g} < k <= 1": int(np.sum((k > threshold) & (k <= 1))),
            "k > 1": int(np.sum(k > 1)),
        }


def loo(obj: Any, var_name: str | None = None) -> LooResult:
    """PSIS-LOO cross-validation from the ``log_likelihood`` group.

    ``var_name`` picks one observed site. With ``None`` and several sites of the same shape
    (``pass_rate_obs`` and ``churn_rate_obs`` per level), their pointwise log-likelihoods are
    summed, so each left-out unit is a whole level with both of its rates.
    """
    ll = group(obj, "log_likelihood")
    names = sorted(ll.data_vars)
    if var_name is not None:
        if var_name not in names:
            raise KeyError(f"log_likelihood has no variable {var_name!r} (it has {names})")
        names = [var_name]
    joint = "+".join(names)
    if len(names) > 1:
        shapes = {ll[n].dims for n in names}
        if len(shapes) > 1:
            raise ValueError(
                f"cannot join log-likelihoods of different dims {shapes}; pass var_name"
            )
    summed = sum(ll[n].astype(float) for n in names).rename(joint)
    data = _assemble({"posterior": group(obj, "posterior"), "log_likelihood": summed.to_dataset()})
    with warnings.catch_warnings():
        # High Pareto-k is reported through LooResult and sbi_churn.inference.diagnostics, in words.
        warnings.filterwarnings("ignore", message=".*Pareto distribution.*")
        res = az.loo(data, pointwise=True, var_name=joint)
    if ARVIZ_MAJOR == 0:
        elpd, p_loo = float(res["elpd_loo"]), float(res["p_loo"])
    else:
        elpd, p_loo = float(res.elpd), float(res.p)
    k = res.pareto_k
    event = [d for d in summed.dims if d not in SAMPLE_DIMS]
    if isinstance(k, xr.DataArray) and event:
        k = k.transpose(*event)
    labels = [position for _, position in entry_labels(summed)]
    pareto_k = pd.Series(np.asarray(k, dtype=float).ravel(), index=labels, name="pareto_k")
    return LooResult(
        joint, elpd, float(res.se), p_loo, pareto_k, float(res.good_k), int(res.n_samples)
    )


def divergences(obj: Any) -> np.ndarray:
    """Number of divergent transitions per chain, ``(n_chains,)`` ints."""
    stats = group(obj, "sample_stats")
    if "diverging" not in stats:
        raise KeyError("sample_stats has no 'diverging' variable")
    return stats["diverging"].astype(int).sum("draw").values


def bfmi(obj: Any) -> np.ndarray | None:
    """Energy Bayesian fraction of missing information per chain, ``(n_chains,)``.

    E-BFMI = sum_n (E_n - E_{n-1})^2 / sum_n (E_n - mean E)^2 over one chain's Hamiltonian
    energies (Betancourt 2016); below 0.3 the momentum resampling explores the energy
    distribution poorly. ``None`` when the run did not record ``energy``.
    """
    if "sample_stats" not in groups(obj) or "energy" not in group(obj, "sample_stats"):
        return None
    stats = group(obj, "sample_stats")
    energy = np.asarray(stats["energy"].transpose("chain", "draw").values, dtype=float)
    num = np.sum(np.diff(energy, axis=1) ** 2, axis=1)
    den = np.sum((energy - energy.mean(axis=1, keepdims=True)) ** 2, axis=1)
    return num / den
