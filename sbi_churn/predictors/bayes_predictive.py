"""Posterior predictive of the Bayesian population predictor: rates, retention, "what if".

Every quantity is computed per posterior draw and summarised at the end, so intervals of
differences (an edited sequence against the base one) use paired draws and are as tight as the
posterior allows. Shapes: draws are ``(n_chains, n_per_chain, n_levels)`` inside this module.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any

import numpy as np
import pandas as pd

from ..tables.errors import SbiChurnError

__all__ = ["PredictiveMixin"]

_CHUNK = 200  # draws per batched mean-field call: bounds memory at ~chunk x grid x levels


class PredictiveMixin:
    """``predict``, ``predict_draws``, ``posterior_predictive``, ``retention_curve``, what-if."""

    supports_draws = True
    #: Posterior draws (about, over all chains) behind a prediction of a sequence other than
    #: the fitted one, whose every draw needs a mean-field pass.
    n_predict_draws: int = 1000

    # -- the sequence and its difficulty residuals ------------------------------------------

    def _source_levels(self, raw: np.ndarray) -> np.ndarray:
        """For each row, its 0-based fitted level if same position and features, else -1."""
        fit = self.features_fit_
        source = np.full(len(raw), -1)
        n = min(len(raw), len(fit))
        same = np.all(np.isclose(raw[:n], fit[:n], rtol=1e-9, atol=1e-12), axis=1)
        source[:n][same] = np.arange(n)[same]
        return source

    def _draw_index(self, thin: bool) -> np.ndarray:
        """Posterior draws used, ``(n_chains, n_per_chain)`` indices into ``samples_``."""
        n_chains = self.mcmc_.num_chains
        per_chain = len(self.samples_["difficulty_sd"]) // n_chains
        keep = per_chain
        if thin:
            keep = max(1, min(per_chain, self.n_predict_draws // n_chains))
        cols = np.linspace(0, per_chain - 1, keep).round().astype(int)
        return np.arange(n_chains)[:, None] * per_chain + cols[None, :]

    def _eps(self, source: np.ndarray, index: np.ndarray, rng) -> np.ndarray:
        """``difficulty_eps`` per draw and row: posterior for fitted levels, prior otherwise."""
        eps = rng.normal(size=(*index.shape, len(source)))
        known = source >= 0
        eps[..., known] = self.samples_["difficulty_eps"][index][..., source[known]]
        return eps

    # -- draws of the rates -----------------------------------------------------------------

    def _latent(self, raw: np.ndarray, eps: np.ndarray, index: np.ndarray) -> dict:
        """Difficulty and mean-field rates per draw for features ``raw`` ``(L, F)`` and
        residuals ``eps``."""
        import jax

        from ..population.bayes_model import POPULATION_SITES, population_params, skill_scale

        s = {k: v[index] for k, v in self.samples_.items()}
        x = self._standardise(raw)
        d = skill_scale(s["skill_sd"])[..., None] * (
            s["difficulty_intercept"][..., None]
            + s["difficulty_coef"] @ x.T
            + s["difficulty_sd"][..., None] * eps
        )
        batched = _batched_rates(self._grid())
        flat_d = d.reshape(-1, d.shape[-1]).astype(np.float32)
        mean_field = population_params({k: s[k].reshape(-1) for k in POPULATION_SITES})
        mean_field = mean_field._replace(temperature=np.ones_like(mean_field.skill_sd))
        params = jax.tree.map(lambda p: np.asarray(p, dtype=np.float32), mean_field)
        out: dict[str, list] = {"pass_rate": [], "pass_rate_sq": [], "churn_rate": []}
        for start in range(0, len(flat_d), _CHUNK):
            part = slice(start, start + _CHUNK)
            chunk = jax.tree.map(lambda p: p[part], params)  # noqa: B023 (used at once)
            rates = batched(flat_d[part], chunk)
            for key in out:
                out[key].append(np.asarray(rates[key], dtype=float))
        latent = {k: np.concatenate(v).reshape(d.shape) for k, v in out.items()}
        return {"difficulty": d, **latent}

    def _players(self, source: np.ndarray) -> np.ndarray | None:
        """Players per row: observed where known, else interpolated in log over positions."""
        if "players" not in self.observed_:
            return None
        levels = self.observed_levels_
        logn = np.log(self.observed_["players"].to_numpy())
        position = np.where(source >= 0, source + 1, np.arange(1, len(source) + 1))
        n = np.exp(np.interp(position, levels, logn))
        observed = np.isin(source + 1, levels) & (source >= 0)
        lookup = dict(zip(levels, self.observed_["players"].to_numpy(), strict=True))
        n[observed] = [lookup[v] for v in source[observed] + 1]
        return np.maximum(np.round(n), 1.0)

    def _observed(self, latent: dict, index: np.ndarray, players, rng) -> dict:
        """Posterior predictive draws of the *observed* rates (the likelihood's noise: a pass
        rate's sampling noise over its players, the churn rate's Beta-binomial)."""
        from ..population.bayes_model import pass_sampling_sd

        kc = self.samples_["churn_precision"][index][..., None]
        mu_c = np.clip(latent["churn_rate"], 1e-6, 1 - 1e-6)
        sigma = pass_sampling_sd(latent["pass_rate"], latent["pass_rate_sq"], players, xp=np)
        noisy = latent["pass_rate"] + sigma * rng.normal(size=sigma.shape)
        pass_obs = np.clip(noisy, 0.0, 1.0)
        p_churn = rng.beta(mu_c * kc, (1 - mu_c) * kc)
        if players is None:
            churn_obs = p_churn
        else:
            n = np.broadcast_to(players, p_churn.shape)
            churn_obs = rng.binomial(n.astype(np.int64), p_churn) / n
        return {"pass_rate": pass_obs, "churn_rate": churn_obs}

    def _sequence_draws(self, raw: np.ndarray, source: np.ndarray, eps=None, index=None, rng=None):
        """Latent and observed draws ``(n_chains, n_per_chain, L)`` for one sequence."""
        rng = np.random.default_rng(self.seed + 1) if rng is None else rng
        fitted = len(raw) == len(self.features_fit_) and np.all(source == np.arange(len(raw)))
        if index is None:
            index = self._draw_index(thin=not fitted)
        if fitted and eps is None:
            latent = {
                name: self.samples_[f"{name}_latent"][index].astype(float)
                for name in ("pass_rate", "pass_rate_sq", "churn_rate")
            }
        else:
            eps = self._eps(source, index, rng) if eps is None else eps
            latent = self._latent(raw, eps, index)
        observed = self._observed(latent, index, self._players(source), rng)
        return latent, observed

    # -- public API -------------------------------------------------------------------------

    def posterior_predictive(self, features: pd.DataFrame | None = None) -> dict[str, np.ndarray]:
        """Posterior predictive draws for a sequence (default: the fitted one).

        Returns ``pass_rate_obs``, ``churn_rate_obs`` (observed rates, likelihood noise
        included) and ``pass_rate_latent``, ``churn_rate_latent`` (mean field), each
        ``(n_chains, n_draws, n_levels)``; for a sequence other than the fitted one the draws
        are thinned to about ``n_predict_draws`` in all.
        """
        self._check_fitted()
        raw = self.features_fit_ if features is None else self._raw(features)
        latent, observed = self._sequence_draws(raw, self._source_levels(raw))
        return {
            "pass_rate_obs": observed["pass_rate"],
            "churn_rate_obs": observed["churn_rate"],
            "pass_rate_latent": latent["pass_rate"],
            "churn_rate_latent": latent["churn_rate"],
        }

    def _predict(self, features: pd.DataFrame, interval: float) -> pd.DataFrame:
        latent, observed = self._draws_of(features)
        return _summarise(features.index, latent, observed, interval)

    def _predict_draws(self, features: pd.DataFrame) -> dict[str, np.ndarray]:
        # The same draws as _predict's (same seed), chains flattened: (n_draws, n_levels).
        _, observed = self._draws_of(features)
        return {k: v.reshape(-1, v.shape[-1]) for k, v in observed.items()}

    def _draws_of(self, features: pd.DataFrame) -> tuple[dict, dict]:
        raw = features.to_numpy(dtype=float)
        return self._sequence_draws(raw, self._source_levels(raw))

    def retention_curve(self, features: pd.DataFrame, interval: float = 0.9) -> pd.DataFrame:
        """Share of starting players still playing after each level, with bands.

        ``retention = prod_{j<=l} (1 - churn_j)`` per draw, from the observed-scale churn
        draws (so model misfit widens the band); ``retention_latent`` is the mean field's.
        """
        self._check_fitted()
        table = self._features_table(features)
        raw = table.to_numpy(dtype=float)
        latent, observed = self._sequence_draws(raw, self._source_levels(raw))
        ret = np.cumprod(1 - observed["churn_rate"], axis=-1)
        lo, hi = _quantiles(ret, interval)
        return pd.DataFrame(
            {
                "retention": ret.mean(axis=(0, 1)),
                "retention_lo": lo,
                "retention_hi": hi,
                "retention_latent": np.cumprod(1 - latent["churn_rate"], axis=-1).mean((0, 1)),
            },
            index=table.index,
        )

    def what_if(self, features: pd.DataFrame, edits: list[dict[str, Any]], interval: float = 0.9):
        """Predicted rates of an edited level sequence and its churn change, with intervals.

        ``edits`` apply in order; levels are named by their number in ``features``:
        ``{"insert": {feature: value, ...}, "after": level}`` (``after=0``: first),
        ``{"remove": level}``, ``{"reorder": [levels...]}`` (a permutation of the levels
        present; inserted levels travel with the level before them),
        ``{"set_features": {feature: value, ...}, "level": level}``.

        Returns a DataFrame indexed by the edited sequence's level with ``source_level``
        (0 for an inserted level), ``edited``, ``pass_rate``/``churn_rate`` with ``_lo``/``_hi``
        (observed scale), ``retention`` with bands and ``churn_change`` with bands: the
        paired-draw difference of the mean-field churn against the same level in the base
        sequence (NaN for inserted levels; a level whose features changed gets a fresh
        difficulty residual, so its change includes that uncertainty).
        ``attrs["final_retention_change"]`` holds ``(mean, lo, hi)`` for the share of players
        left after the last level.
        """
        self._check_fitted()
        base = self._features_table(features)
        raw = base.to_numpy(dtype=float)
        columns = list(base.columns)
        rows = _apply_edits(
            [(int(lv), raw[i], False) for i, lv in enumerate(base.index)], edits, columns
        )
        rng = np.random.default_rng(self.seed + 2)
        index = self._draw_index(thin=True)
        base_source = self._source_levels(raw)
        base_eps = self._eps(base_source, index, rng)
        new_raw = np.array([r[1] for r in rows], dtype=float).reshape(len(rows), len(columns))
        new_eps = rng.normal(size=(*index.shape, len(rows)))
        new_source = np.full(len(rows), -1)
        for j, (level, _, changed) in enumerate(rows):
            if level > 0 and not changed:
                new_eps[..., j] = base_eps[..., level - 1]
                new_source[j] = base_source[level - 1]
        lat_base, _ = self._sequence_draws(raw, base_source, eps=base_eps, index=index, rng=rng)
        lat_new, obs_new = self._sequence_draws(
            new_raw, new_source, eps=new_eps, index=index, rng=rng
        )
        levels = pd.Index(np.arange(1, len(rows) + 1), name="level")
        table = _summarise(levels, lat_new, obs_new, interval)
        table.insert(0, "source_level", [r[0] for r in rows])
        table.insert(1, "edited", [r[2] or r[0] == 0 for r in rows])
        ret_new = np.cumprod(1 - lat_new["churn_rate"], axis=-1)
        table["retention"] = ret_new.mean(axis=(0, 1))
        table["retention_lo"], table["retention_hi"] = _quantiles(ret_new, interval)
        change = np.full(lat_new["churn_rate"].shape, np.nan)
        for j, (level, _, _) in enumerate(rows):
            if level > 0:
                change[..., j] = (
                    lat_new["churn_rate"][..., j] - lat_base["churn_rate"][..., level - 1]
                )
        table["churn_change"] = change.mean(axis=(0, 1))
        table["churn_change_lo"], table["churn_change_hi"] = _quantiles(change, interval)
        final = ret_new[..., -1] - np.cumprod(1 - lat_base["churn_rate"], axis=-1)[..., -1]
        lo, hi = _quantiles(final[..., None], interval)
        table.attrs["final_retention_change"] = (float(final.mean()), float(lo[0]), float(hi[0]))
        return table

    def removal_retention_changes(
        self, features: pd.DataFrame, levels: list[int], interval: float = 0.9
    ) -> dict[int, tuple[float, float, float]]:
        """For each of ``levels``, the change in the share of players left after the last
        level when that level alone is removed: ``level -> (mean, lo, hi)``.

        The same paired draws as ``what_if(features, [{"remove": level}])``'s
        ``attrs["final_retention_change"]``, with the base sequence's mean field computed once
        for all the levels, and no observation noise drawn (the retention is the mean field's).
        """
        self._check_fitted()
        base = self._features_table(features)
        raw = base.to_numpy(dtype=float)
        positions = {int(lv): i for i, lv in enumerate(base.index)}
        unknown = [lv for lv in levels if int(lv) not in positions]
        if unknown:
            raise SbiChurnError(f"level {unknown[0]} to remove is not in the features table")
        if len(raw) < 2:
            raise SbiChurnError("removing the only level of a sequence leaves no sequence")
        rng = np.random.default_rng(self.seed + 2)  # what_if's stream: the same draws
        index = self._draw_index(thin=True)
        base_eps = self._eps(self._source_levels(raw), index, rng)
        base_final = np.prod(1 - self._latent(raw, base_eps, index)["churn_rate"], axis=-1)
        out = {}
        for level in levels:
            keep = np.arange(len(raw)) != positions[int(level)]
            edited = self._latent(raw[keep], base_eps[..., keep], index)
            final = np.prod(1 - edited["churn_rate"], axis=-1) - base_final
            lo, hi = _quantiles(final.reshape(-1, 1), interval)
            out[int(level)] = (float(final.mean()), float(lo[0]), float(hi[0]))
        return out

    # -- helpers ----------------------------------------------------------------------------

    def _features_table(self, features: pd.DataFrame) -> pd.DataFrame:
        from .base import check_predict_inputs

        table = check_predict_inputs(features)
        return table[list(self.feature_names_in_)]

    def _raw(self, features: pd.DataFrame) -> np.ndarray:
        return self._features_table(features).to_numpy(dtype=float)


@lru_cache(maxsize=8)
def _batched_rates(grid):
    """The mean field vmapped over draws and compiled once per grid."""
    import jax

    from ..population.typegrid import level_rates

    return jax.jit(jax.vmap(lambda d, params: level_rates(d, params, grid)))


def _quantiles(draws: np.ndarray, interval: float) -> tuple[np.ndarray, np.ndarray]:
    """Equal-tailed ``interval`` bounds over the draw axes (all but the last)."""
    if not 0 < interval < 1:
        raise SbiChurnError(f"interval must be a probability in (0, 1), not {interval!r}")
    flat = draws.reshape(-1, draws.shape[-1])
    tail = (1 - interval) / 2
    lo = np.full(flat.shape[1], np.nan)
    hi = lo.copy()
    some = ~np.all(np.isnan(flat), axis=0)  # all-NaN columns (inserted levels' change) stay NaN
    if some.any():
        lo[some], hi[some] = np.nanquantile(flat[:, some], [tail, 1 - tail], axis=0)
    return lo, hi


def _summarise(levels: pd.Index, latent: dict, observed: dict, interval: float) -> pd.DataFrame:
    table = pd.DataFrame(index=pd.Index(levels, name="level"))
    for name in ("pass_rate", "churn_rate"):
        table[name] = observed[name].mean(axis=(0, 1))
        table[f"{name}_lo"], table[f"{name}_hi"] = _quantiles(observed[name], interval)
    for name in ("pass_rate", "churn_rate"):
        table[f"{name}_latent"] = latent[name].mean(axis=(0, 1))
    return table


def _apply_edits(rows: list, edits: list[dict[str, Any]], columns: list[str]) -> list:
    """Apply ``what_if`` edits to rows ``(base_level or 0, feature_vector, changed)``."""

    def position(level: int) -> int:
        for j, row in enumerate(rows):
            if row[0] == level:
                return j
        raise SbiChurnError(f"what_if: level {level} is not in the sequence (removed already?)")

    def vector(values: dict, start=None) -> np.ndarray:
        unknown = set(values) - set(columns)
        if unknown:
            raise SbiChurnError(
                f"what_if: unknown feature {sorted(unknown)[0]!r}; features are "
                + ", ".join(columns)
            )
        if start is None and set(values) != set(columns):
            missing = sorted(set(columns) - set(values))[0]
            raise SbiChurnError(
                f"what_if: an inserted level needs every feature; {missing!r} is missing"
            )
        out = np.array(start, dtype=float) if start is not None else np.zeros(len(columns))
        for name, value in values.items():
            out[columns.index(name)] = float(value)
        return out

    for edit in edits:
        if "insert" in edit:
            after = int(edit.get("after", len(rows)))
            at = 0 if after == 0 else position(after) + 1
            rows.insert(at, (0, vector(dict(edit["insert"])), True))
        elif "remove" in edit:
            rows.pop(position(int(edit["remove"])))
        elif "reorder" in edit:
            order = [int(v) for v in edit["reorder"]]
            present = sorted(r[0] for r in rows if r[0] > 0)
            if sorted(order) != present:
                raise SbiChurnError("what_if: reorder must list every level present exactly once")
            blocks: dict[int, list] = {0: []}
            current = 0
            for row in rows:
                current = row[0] if row[0] > 0 else current
                blocks.setdefault(current, []).append(row)
            rows[:] = blocks[0] + [row for level in order for row in blocks[level]]
        elif "set_features" in edit:
            j = position(int(edit["level"]))
            level, values, _ = rows[j]
            rows[j] = (level, vector(dict(edit["set_features"]), values), True)
        else:
            raise SbiChurnError(
                f"what_if: unknown edit {edit!r}; use insert, remove, reorder or set_features"
            )
    if not rows:
        raise SbiChurnError("what_if: the edited sequence has no levels left")
    return rows
