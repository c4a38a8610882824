"""The misspecified test worlds: contracts, seeding, drawn ranges, magnitudes, closed forms."""

from __future__ import annotations

import math
from dataclasses import fields

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from sbi_churn.features import compute_features
from sbi_churn.tables import validate_human, validate_runs
from sbi_churn.worlds.cohort import simulate_players
from sbi_churn.worlds.misspecified import (
    DRAW_RANGES,
    World,
    WorldSettings,
    draw_worlds,
    simulate_world,
)

SMALL = {"n_levels": 60, "n_players": 5_000, "ppo_runs": 50}
#: Beyond four standard errors a correct simulation fails about once in 16 000 checks.
Z = 4.0


@pytest.fixture(scope="module")
def worlds() -> list[World]:
    return list(draw_worlds(3, seed=0, **SMALL))


def _switched_off(**overrides) -> WorldSettings:
    """Every mechanism off: one skill, no learning, no luck, no quitting but what is asked for."""
    base = {
        "n_levels": 2,
        "n_players": 20_000,
        "skill_sd": 0.0,
        "luck_floor": 0.0,
        "cross_level_learning": 0.0,
        "within_level_learning": 0.0,
        "skill_drift_sd": 0.0,
        "persistence_min": 10_000.0,  # clipped to max_attempts
        "frustration_quit_max": 0.0,
        "boredom_max": 0.0,
        "background_hazard": 0.0,
    }
    return WorldSettings(**{**base, **overrides})


def test_tables_meet_their_contracts(worlds):
    for world in worlds:
        pd.testing.assert_frame_equal(validate_runs(world.runs), world.runs)
        pd.testing.assert_frame_equal(validate_human(world.human), world.human)
        assert set(world.runs["agent"]) == {"ppo", "mcts-drl-myopic"}
        counts = world.runs.groupby("agent").size()
        assert counts["ppo"] == 50 * world.n_levels
        assert counts["mcts-drl-myopic"] == 20 * world.n_levels
        ppo = world.runs[world.runs["agent"] == "ppo"]
        mcts = world.runs[world.runs["agent"] == "mcts-drl-myopic"]
        limits = world.truth.set_index("level")["human_move_limit"]
        assert (ppo["move_budget"].to_numpy() == 4 * limits.loc[ppo["level"]].to_numpy()).all()
        assert (mcts["move_budget"].to_numpy() == limits.loc[mcts["level"]].to_numpy()).all()
        assert world.human["players"].min() >= 1
        assert world.human["level"].tolist() == list(range(1, world.n_levels + 1))


def test_released_and_new_levels(worlds):
    for world in worlds:
        assert world.n_released == world.settings.n_released
        assert world.released_human["level"].max() == world.n_released
        assert world.new_human["level"].min() == world.n_released + 1
        assert len(world.released_human) + len(world.new_human) == len(world.human)
        assert world.new_levels.tolist() == list(range(world.n_released + 1, world.n_levels + 1))
        assert world.truth["released"].sum() == world.n_released
        # The difficulty trend makes new levels harder on average.
        by_role = world.truth.groupby("released")["difficulty"].mean()
        assert by_role[False] > by_role[True]


def test_same_seed_same_tables_other_seed_differs():
    settings = WorldSettings.draw(7, **SMALL)
    one, two = simulate_world(settings, 3), simulate_world(settings, 3)
    for name in ("runs", "human", "truth"):
        pd.testing.assert_frame_equal(getattr(one, name), getattr(two, name))
    other = simulate_world(settings, 4)
    assert not one.human["pass_rate"].equals(other.human["pass_rate"])
    assert not one.runs["passed"].equals(other.runs["passed"])
    assert WorldSettings.draw(7) == WorldSettings.draw(7) != WorldSettings.draw(8)


def test_drawn_settings_stay_in_their_documented_ranges():
    names = {f.name for f in fields(WorldSettings)}
    assert set(DRAW_RANGES) <= names
    draws = [WorldSettings.draw(seed) for seed in range(200)]
    for name, (low, high, how) in DRAW_RANGES.items():
        values = np.array([getattr(d, name) for d in draws], dtype=float)
        assert values.min() >= low and values.max() <= high, name
        if how == "integer" or name == "n_players":
            assert all(isinstance(getattr(d, name), int) for d in draws), name
        # Drawn over the range, not stuck at one value: both tenths at the ends are visited
        # (a miss has probability 0.9 ** 200 per end, on the scale the field is drawn on).
        scale = np.log if how == "log-uniform" else (lambda x: x)
        lo, hi, v = scale(low), scale(high), scale(values)
        assert v.min() < lo + 0.1 * (hi - lo) and v.max() > hi - 0.1 * (hi - lo), name
    # Fixing a field leaves the other draws as they were.
    fixed = WorldSettings.draw(5, n_players=5_000)
    assert fixed.n_players == 5_000
    assert fixed.difficulty_trend == WorldSettings.draw(5).difficulty_trend


def test_rates_have_the_target_magnitudes(worlds):
    for world in worlds:
        pass_rate, churn_rate = world.human["pass_rate"], world.human["churn_rate"]
        assert pass_rate.min() < 0.3 and pass_rate.max() > 0.9
        assert pass_rate.quantile(0.95) - pass_rate.quantile(0.05) > 0.4
        assert 0.002 < churn_rate.median() < 0.05
    spiky = simulate_world(WorldSettings.draw(1, spike_share=0.04, **SMALL), 1)
    assert spiky.truth["spike"].any()
    assert spiky.human["churn_rate"].max() > 0.05
    spikes = spiky.truth[spiky.truth["spike"]]
    calm = spiky.truth[~spiky.truth["spike"]]
    assert spikes["churn_rate"].mean() > 2 * calm["churn_rate"].median()


def test_a_cohort_that_dies_out_ends_the_sequence():
    settings = _switched_off(n_levels=50, n_players=30, background_hazard=0.5, ppo_runs=5)
    world = simulate_world(settings, 0)
    assert 2 <= world.n_levels < 50
    assert world.runs["level"].max() == world.n_levels == len(world.human) == len(world.truth)
    assert 1 <= world.n_released < world.n_levels
    with pytest.raises(ValueError, match="n_players"):
        simulate_world(_switched_off(n_players=1, background_hazard=0.999, ppo_runs=5), 0)


def test_background_hazard_alone_matches_its_closed_form():
    """A level nobody can fail, only the background hazard: churn ``h`` and ``N (1-h)^(l-1)``
    players at level ``l``; tolerances are binomial standard errors."""
    hazard, n_levels = 0.02, 10
    settings = _switched_off(n_levels=n_levels, background_hazard=hazard)
    cohort = simulate_players(settings, np.full(n_levels, -40.0), seed=11)
    assert (cohort["pass_rate"] == 1.0).all() and (cohort["mean_attempts"] == 1.0).all()
    tries = cohort["players"].sum()
    churned = (cohort["churn_rate"] * cohort["players"]).sum()
    assert abs(churned / tries - hazard) < Z * math.sqrt(hazard * (1 - hazard) / tries)
    survive = (1 - hazard) ** (n_levels - 1)
    n = settings.n_players
    last = cohort["players"].iloc[-1]
    assert abs(last - n * survive) < Z * math.sqrt(n * survive * (1 - survive))


def test_pass_rate_and_giving_up_match_their_closed_forms():
    """One skill, pass probability ``p`` per attempt, at most ``K`` attempts:
    ``E[1/A; pass] = sum_k p q^(k-1) / k`` and churn ``q^K``."""
    p, max_attempts = 0.3, 5
    settings = _switched_off(n_levels=2, max_attempts=max_attempts)
    cohort = simulate_players(settings, np.full(2, -stats.norm.ppf(p)), seed=12)
    n = settings.n_players
    q = 1 - p
    k = np.arange(1, max_attempts + 1)
    mean = np.sum(p * q ** (k - 1) / k)
    second = np.sum(p * q ** (k - 1) / k**2)
    first = cohort.iloc[0]
    assert abs(first["pass_rate"] - mean) < Z * math.sqrt((second - mean**2) / n)
    give_up = q**max_attempts
    assert abs(first["churn_rate"] - give_up) < Z * math.sqrt(give_up * (1 - give_up) / n)
    assert first["quit_persistence"] == round(first["churn_rate"] * n)


def test_features_work_and_best_run_goals_saturate(worlds):
    for world in worlds:
        ppo = compute_features(world.runs, "ppo", "F3P")
        mcts = compute_features(world.runs, "mcts-drl-myopic", "F3P")
        assert len(ppo) == len(mcts) == world.n_levels
        goals = ppo.set_index("level")["goals_cleared_pct_best5_mean"]
        truth = world.truth.set_index("level")
        easiest = truth["difficulty"].nsmallest(10).index
        assert (goals.loc[easiest] == 1.0).all()
        # Constant on most released levels; below 1 only where under 5 % of the runs pass.
        released = goals.loc[truth.index[truth["released"]]]
        assert (released == 1.0).mean() > 0.7
        hardest = truth["difficulty"].nlargest(5).index
        assert (goals.loc[hardest] < 1.0).any()
        # Informative but imperfect: PPO's pass mean ranks levels by human pass rate.
        rho = stats.spearmanr(ppo["pass_mean"], world.human["pass_rate"]).statistic
        assert 0.3 < rho < 0.99


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("n_levels", 1),
        ("n_levels", 60.5),
        ("background_hazard", 1.0),
        ("background_hazard", -0.001),
        ("spike_share", 1.5),
        ("persistence_tail", 0.0),
        ("n_players", 0),
        ("release_share", 1.0),
    ],
)
def test_bad_settings_name_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        WorldSettings(**{field: value})


def test_bad_draw_and_seed_are_refused():
    with pytest.raises(ValueError, match="n_playerz"):
        WorldSettings.draw(0, n_playerz=10)
    with pytest.raises(ValueError, match="seed"):
        simulate_world(WorldSettings(**SMALL), -1)
