"""The human cohort of a misspecified test world (:mod:`sbi_churn.worlds.misspecified`), by player.

Players work through the levels in order; a level is left only by passing it (then the next
level) or by quitting the game. Everything is vectorised over players in numpy, with a loop over
levels and attempts; per-player state is a few 1-D arrays (float32 / int16 / bool), never a
players x levels matrix, so a million players fit in tens of megabytes.

Traits of player ``i``, drawn once:

* skill ``s_i ~ N(0, skill_sd)``;
* persistence ``m_i = min(max_attempts, floor(persistence_min * U_i ** (-1 / persistence_tail)))``
  with ``U_i ~ U(0, 1]``: a Pareto number of failed attempts tolerated on one level,
  ``P(m_i > x) = (persistence_min / x) ** persistence_tail`` (heavy-tailed: a few players try
  almost forever);
* boredom proneness ``kappa_i ~ Gamma(boredom_shape, 1 / boredom_shape)`` (mean 1).

At the start of level ``l`` (``n_i`` = levels passed so far):

* skill drift, a random walk: ``s_i <- s_i + skill_drift_sd * N(0, 1)``;
* learning across levels: ``a_i = s_i + cross_level_learning * log(1 + n_i)``.

Attempt ``k = 1, 2, ...`` of level ``l`` with difficulty ``d_l`` passes with probability

    ``p_ilk = luck_floor + (1 - luck_floor) * Phi(a_i + within_level_learning * (k - 1) - d_l)``

(a probit link with a floor of lucky boards: not the logistic of the Bayesian model). Then:

* background hazard: with probability ``background_hazard`` the player leaves for reasons
  outside the game, whatever the outcome of the attempt;
* after a failure, frustration ``F_i <- F_i + 1`` and the player quits with probability
  ``frustration_quit_max * F_i**2 / (F_i**2 + frustration_half**2)`` (a Hill curve: little
  effect until ``F_i`` nears ``frustration_half``); ``F_i`` is carried across levels, so a
  streak of hard levels builds it up;
* after ``m_i`` failures on this level (or ``max_attempts`` attempts) the player gives up and
  quits the game;
* after a pass, frustration decays, ``F_i <- frustration_carry * F_i``, and a player who passed
  at the first attempt is bored (quits) with probability
  ``min(1, boredom_max * kappa_i * max(0, (p_il1 - boredom_ease) / (1 - boredom_ease)))``:
  a level passed at once that was nearly certain to be passed.

Telemetry of level ``l`` over the ``N_l`` players who tried it: ``pass_rate`` = mean of
``1 / attempts`` (0 if not passed), ``churn_rate`` = share who quit the game at ``l``
(a quit after a pass counts). The simulation stops at the first level nobody reaches.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import pandas as pd
from scipy import special

if TYPE_CHECKING:
    from .misspecified import WorldSettings

__all__ = ["QUIT_CAUSES", "simulate_players"]

#: Columns of :func:`simulate_players` counting quits by cause (codes 1-4 in this order).
QUIT_CAUSES = ("quit_background", "quit_frustration", "quit_persistence", "quit_boredom")


def _persistence(rng: np.random.Generator, settings: WorldSettings, n: int) -> np.ndarray:
    # 1 - U is in (0, 1], so the power is finite.
    u = 1.0 - rng.random(n)
    tolerated = np.floor(settings.persistence_min * u ** (-1.0 / settings.persistence_tail))
    return np.clip(tolerated, 1, settings.max_attempts).astype(np.int16)


def simulate_players(
    settings: WorldSettings, difficulty: np.ndarray, seed: int | list[int]
) -> pd.DataFrame:
    """Simulate ``settings.n_players`` players through levels of the given ``difficulty``.

    Parameters
    ----------
    settings:
        The world's :class:`~sbi_churn.worlds.misspecified.WorldSettings` (only its human fields
        are read).
    difficulty:
        ``(n_levels,)`` human difficulty ``d_l`` on the probit scale of the skills.
    seed:
        Seed of the one generator that draws everything, in a fixed order.

    Returns
    -------
    One row per level that at least one player tried: ``level``, ``players``, ``pass_rate``,
    ``churn_rate``, ``passed`` (count), ``mean_attempts`` and the quit counts of
    :data:`QUIT_CAUSES`.
    """
    rng = np.random.default_rng(seed)
    n = int(settings.n_players)
    difficulty = np.asarray(difficulty, dtype=np.float64)
    skill = rng.normal(0.0, settings.skill_sd, n).astype(np.float32)
    persistence = _persistence(rng, settings, n)
    proneness = rng.gamma(settings.boredom_shape, 1.0 / settings.boredom_shape, n)
    proneness = proneness.astype(np.float32)
    frustration = np.zeros(n, dtype=np.float32)
    levels_passed = np.zeros(n, dtype=np.int16)
    playing = np.ones(n, dtype=bool)
    luck = settings.luck_floor
    half_sq = settings.frustration_half**2

    rows = []
    for index, d in enumerate(difficulty):
        who = np.flatnonzero(playing)
        if who.size == 0:
            break
        m = who.size
        if settings.skill_drift_sd > 0:
            skill[who] += np.float32(settings.skill_drift_sd) * rng.standard_normal(
                m, dtype=np.float32
            )
        ability = skill[who] + np.float32(settings.cross_level_learning) * np.log1p(
            levels_passed[who].astype(np.float32)
        )
        tolerated = persistence[who]
        frustrated = frustration[who]
        attempts = np.zeros(m, dtype=np.int16)
        passed = np.zeros(m, dtype=bool)
        first_p = np.zeros(m, dtype=np.float32)
        cause = np.zeros(m, dtype=np.int8)  # 0: still playing, else 1 + QUIT_CAUSES index
        trying = np.arange(m)
        for k in range(settings.max_attempts):
            shifted = ability[trying] + np.float32(settings.within_level_learning * k - d)
            p = luck + (1.0 - luck) * special.ndtr(shifted)
            if k == 0:
                first_p = p.astype(np.float32)
            attempts[trying] += 1
            success = rng.random(trying.size, dtype=np.float32) < p
            left = rng.random(trying.size, dtype=np.float32) < settings.background_hazard
            passed[trying[success]] = True
            failed = ~success
            frustrated[trying[failed]] += 1.0
            f_sq = frustrated[trying] ** 2
            hazard = settings.frustration_quit_max * f_sq / (f_sq + half_sq)
            fed_up = failed & (rng.random(trying.size, dtype=np.float32) < hazard)
            exhausted = failed & (attempts[trying] >= tolerated[trying])
            # Any of them ends the game; where several apply, the later one here is recorded.
            for code, quits in ((3, exhausted), (2, fed_up), (1, left)):
                cause[trying[quits]] = code
            trying = trying[failed & ~left & ~fed_up & ~exhausted]
            if trying.size == 0:
                break
        cause[trying] = 3  # still failing after max_attempts: gave up

        ramp = np.clip((first_p - settings.boredom_ease) / (1.0 - settings.boredom_ease), 0, 1)
        bored_p = np.minimum(1.0, settings.boredom_max * proneness[who] * ramp)
        easy_pass = passed & (attempts == 1) & (cause == 0)
        bored = easy_pass & (rng.random(m, dtype=np.float32) < bored_p)
        cause[bored] = 4

        frustrated[passed] *= np.float32(settings.frustration_carry)
        frustration[who] = frustrated
        levels_passed[who[passed]] += 1
        churned = cause > 0
        playing[who[churned]] = False
        score = np.where(passed, 1.0 / np.maximum(attempts, 1), 0.0)
        row = {
            "level": index + 1,
            "players": m,
            "pass_rate": float(score.mean()),
            "churn_rate": float(churned.mean()),
            "passed": int(passed.sum()),
            "mean_attempts": float(attempts.mean()),
        }
        for code, name in enumerate(QUIT_CAUSES, start=1):
            row[name] = int((cause == code).sum())
        rows.append(row)
    return pd.DataFrame(rows)
