"""The cohort simulator of the virtual-human benchmark.

A cohort of players works through a level sequence. Its churn behaviour is deliberately richer
than any predictor's population model, so that no predictor is scored against its own
assumptions (design brief, "The virtual-human benchmark"):

Traits, drawn once per player ``i``:
    skill ``s_i ~ N(skill_mean, skill_sd)`` on the skill scale of the pass-probability curves;
    frustration tolerance ``tau_i ~ LogNormal(log tolerance_median, tolerance_sd)``;
    boredom proneness ``kappa_i ~ Gamma(boredom_shape, 1 / boredom_shape)`` (mean 1).

Per level ``l``, while the player is still trying:
    effective skill ``s_i + cross_level_learning * log1p(n_passed_i) + within_level_gain * f``
    after ``f`` failures on this level (slow learning across levels, practice within one);
    an attempt passes with the level's human-like pass probability ``P_l(skill)``
    (Monte-Carlo estimates of the game played by the human-like policy, monotone in skill);
    after a failure the frustration ``F_i`` grows by one and the player quits with probability
    ``frustration_quit_max * sigmoid((F_i - tau_i) / frustration_scale)``;
    the player gives up on a level after ``max_attempts`` (then quits the game).

After passing:
    frustration decays, ``F_i <- frustration_carry * F_i`` (it builds across hard streaks);
    a player who passed at the first attempt with a large share of moves left is bored with
    probability ``boredom_max * kappa_i * ease ** boredom_power`` where
    ``ease = P_l(skill) * moves_left_ratio_l(skill)`` — boredom when a level is too easy.

Every player who tried a level also leaves with the background hazard ``background_hazard``
(reasons outside the game).

Observed per level (the Human table): ``players`` who tried it, ``pass_rate`` = mean over them
of ``1 / attempts`` if passed else 0, ``churn_rate`` = share of them who quit at this level.
Everything is vectorised over players; randomness comes from one seeded generator, in a fixed
order, so a cohort is bit-identical from its seed.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import pandas as pd

from ..tables import validate_human
from ..tables.errors import SbiChurnError

__all__ = ["CohortConfig", "SkillCurves", "simulate_cohort"]


@dataclass(frozen=True)
class CohortConfig:
    """Trait and behaviour settings of the virtual cohort (see the module docstring)."""

    # Calibrated on the committed skill curves so that the Human table has the paper's game's
    # magnitudes: pass rates 0.1-0.9 (5 %-95 % quantiles about 0.21-0.89), churn 0.4 %-3.6 %
    # per level (5 %-95 %) with spikes at the hardest levels, about one player in eight
    # reaching level 168. The human-like policy is the weaker player at skill 0, so the cohort
    # sits below it; tolerant, slowly frustrated players keep spike-level churn near 15 %.
    n_players: int = 95_266
    skill_mean: float = -1.5
    skill_sd: float = 1.0
    tolerance_median: float = 12.0
    tolerance_sd: float = 0.8
    frustration_scale: float = 4.0
    frustration_quit_max: float = 0.025
    frustration_carry: float = 0.3
    boredom_max: float = 0.06
    boredom_shape: float = 2.0
    boredom_power: float = 3.0
    background_hazard: float = 0.003
    cross_level_learning: float = 0.15
    within_level_gain: float = 0.1
    max_attempts: int = 60

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class SkillCurves:
    """Per-level outcome of the human-like policy as a function of skill.

    Attributes
    ----------
    skill_grid:
        ``(n_skills,)`` increasing skill values where the curves were estimated.
    pass_probability:
        ``(n_levels, n_skills)`` probability that one attempt passes; non-decreasing in skill.
    moves_left_ratio:
        ``(n_levels, n_skills)`` mean share of the move limit left when passing.
    """

    skill_grid: np.ndarray
    pass_probability: np.ndarray
    moves_left_ratio: np.ndarray

    def __post_init__(self) -> None:
        grid = np.asarray(self.skill_grid, dtype=float)
        p = np.asarray(self.pass_probability, dtype=float)
        m = np.asarray(self.moves_left_ratio, dtype=float)
        if grid.ndim != 1 or grid.size < 2 or np.any(np.diff(grid) <= 0):
            raise SbiChurnError("skill_grid must be 1-D and strictly increasing (>= 2 points).")
        if p.ndim != 2 or p.shape[1] != grid.size or m.shape != p.shape:
            raise SbiChurnError(
                f"pass_probability and moves_left_ratio must have shape (n_levels, "
                f"{grid.size}); got {p.shape} and {m.shape}."
            )
        for name, arr in (("pass_probability", p), ("moves_left_ratio", m)):
            if not np.all(np.isfinite(arr)) or arr.min() < 0 or arr.max() > 1:
                raise SbiChurnError(f"{name} must hold finite values in [0, 1].")
        if np.any(np.diff(p, axis=1) < -1e-12):
            level = int(np.flatnonzero(np.any(np.diff(p, axis=1) < -1e-12, axis=1))[0]) + 1
            raise SbiChurnError(f"pass_probability of level {level} decreases with skill.")
        object.__setattr__(self, "skill_grid", grid)
        object.__setattr__(self, "pass_probability", p)
        object.__setattr__(self, "moves_left_ratio", m)

    @property
    def n_levels(self) -> int:
        return self.pass_probability.shape[0]

    def at(self, level_index: int, skill: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pass probability and moves-left ratio of a level (0-based) at each skill."""
        grid = self.skill_grid
        return (
            np.interp(skill, grid, self.pass_probability[level_index]),
            np.interp(skill, grid, self.moves_left_ratio[level_index]),
        )


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return 1.0 / (1.0 + np.exp(-x))


def simulate_cohort(
    curves: SkillCurves, config: CohortConfig = CohortConfig(), *, seed: int = 0
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Simulate a cohort through every level of ``curves``.

    Returns
    -------
    human:
        The Human table (``level``, ``pass_rate``, ``churn_rate``, ``players``), validated.
        Levels that no player reached are absent.
    attempts:
        Per-level behaviour statistics: ``players``, ``passed``, ``mean_attempts``,
        ``first_try_share``, and the quits by cause (``quit_frustration``, ``quit_boredom``,
        ``quit_background``, ``quit_gave_up``).
    """
    rng = np.random.default_rng(seed)
    n = int(config.n_players)
    if n < 1:
        raise SbiChurnError(f"n_players must be >= 1; got {n}.")
    skill = rng.normal(config.skill_mean, config.skill_sd, n)
    tolerance = np.exp(rng.normal(np.log(config.tolerance_median), config.tolerance_sd, n))
    proneness = rng.gamma(config.boredom_shape, 1.0 / config.boredom_shape, n)
    frustration = np.zeros(n)
    n_passed = np.zeros(n)
    playing = np.ones(n, dtype=bool)

    human_rows, attempt_rows = [], []
    for index in range(curves.n_levels):
        who = np.flatnonzero(playing)
        if who.size == 0:
            break
        m = who.size
        attempts = np.zeros(m, dtype=np.int64)
        passed = np.zeros(m, dtype=bool)
        quit_frustration = np.zeros(m, dtype=bool)
        trying = np.ones(m, dtype=bool)
        base_skill = skill[who] + config.cross_level_learning * np.log1p(n_passed[who])
        for _ in range(config.max_attempts):
            t = np.flatnonzero(trying)
            if t.size == 0:
                break
            effective = base_skill[t] + config.within_level_gain * attempts[t]
            p_pass, _ = curves.at(index, effective)
            attempts[t] += 1
            success = rng.random(t.size) < p_pass
            passed[t[success]] = True
            failed = t[~success]
            frustration[who[failed]] += 1.0
            hazard = config.frustration_quit_max * _sigmoid(
                (frustration[who[failed]] - tolerance[who[failed]]) / config.frustration_scale
            )
            quits = rng.random(failed.size) < hazard
            quit_frustration[failed[quits]] = True
            trying[t[success]] = False
            trying[failed[quits]] = False
        gave_up = trying.copy()  # still failing after max_attempts

        # Boredom after an easy pass: first try, many moves left.
        p_at, moves_left = curves.at(index, base_skill)
        ease = p_at * moves_left
        first_try = passed & (attempts == 1)
        bored_p = np.clip(config.boredom_max * proneness[who] * ease**config.boredom_power, 0, 1)
        bored = first_try & (rng.random(m) < bored_p)
        background = rng.random(m) < config.background_hazard
        frustration[who[passed]] *= config.frustration_carry
        n_passed[who[passed]] += 1

        churned = quit_frustration | gave_up | bored | background
        playing[who[churned]] = False
        level = index + 1
        pass_score = np.where(passed, 1.0 / np.maximum(attempts, 1), 0.0)
        human_rows.append(
            {
                "level": level,
                "pass_rate": float(pass_score.mean()),
                "churn_rate": float(churned.mean()),
                "players": int(m),
            }
        )
        attempt_rows.append(
            {
                "level": level,
                "players": int(m),
                "passed": int(passed.sum()),
                "mean_attempts": float(attempts.mean()),
                "first_try_share": float(first_try.mean()),
                "quit_frustration": int(quit_frustration.sum()),
                "quit_boredom": int((bored & ~quit_frustration).sum()),
                "quit_background": int((background & ~(quit_frustration | gave_up | bored)).sum()),
                "quit_gave_up": int(gave_up.sum()),
            }
        )
    human = validate_human(pd.DataFrame(human_rows), source="simulate_cohort")
    return human, pd.DataFrame(attempt_rows)
