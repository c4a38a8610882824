"""The paper's extended predictor: the population simulation and its CMA-ES fit."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from sbi_churn.population.paper_simulation import (
    PopulationParams,
    PopulationSimulator,
    simulate_population,
)
from sbi_churn.predictors.extended import ExtendedPredictor
from sbi_churn.worlds.synthetic import simulate_difficulty

TRUTH = PopulationParams()


def simulated_sequence(n_levels: int, n_players: int, seed: int = 7):
    """Features whose baseline prediction is affine in the true difficulty, and human rates.

    With one feature ``pass_mean = 0.5 - 0.15 d`` and ``d`` standardised over the sequence, the
    normalised baseline prediction is ``d`` itself whatever the regression's fit, so the
    predictor sees the true difficulty.
    """
    d = simulate_difficulty(n_levels, seed=3)
    result = simulate_population(d, TRUTH, n_players, seed=seed)
    levels = np.arange(1, n_levels + 1)
    human = pd.DataFrame(
        {"level": levels, "pass_rate": result.pass_rate, "churn_rate": result.churn_rate}
    )
    features = pd.DataFrame({"level": levels, "pass_mean": 0.5 - 0.15 * d})
    return d, result, features, human


def test_difficulty_is_the_normalised_baseline_pass_rate_prediction():
    d, _, features, human = simulated_sequence(25, 3000)
    model = ExtendedPredictor(population=TRUTH, n_seeds=1).fit(features, human.iloc[::2])
    np.testing.assert_allclose(model.difficulty(features.set_index("level")), d, atol=1e-9)


def test_true_parameters_reproduce_the_simulated_rates_within_monte_carlo_error():
    _, result, features, human = simulated_sequence(30, 20_000)
    model = ExtendedPredictor(population=TRUTH, n_seeds=5, n_players_predict=8000)
    predicted = model.fit(features, human).predict(features)
    for rate in ("pass_rate", "churn_rate"):
        se = np.sqrt(predicted[f"{rate}_mc_se"] ** 2 + getattr(result, f"{rate}_se") ** 2)
        z = (predicted[rate].to_numpy() - human[rate].to_numpy()) / se.to_numpy()
        # 60 comparisons: |z| < 4 fails by chance with probability about 60 * 6e-5.
        assert np.abs(z).max() < 4, (rate, np.abs(z).max())


def test_cma_es_recovers_the_population_parameters_approximately():
    _, _, features, human = simulated_sequence(15, 30_000)
    start = PopulationParams(
        skill_mean=0.0,
        skill_sd=1.2,
        difficulty_scale=1.3,
        learning_rate=0.05,
        persistence_mean=6.0,
        boredom_mean=0.03,
    )
    model = ExtendedPredictor(
        n_seeds=1, n_players_fit=2000, max_evaluations=150, initial=start, n_players_predict=10_000
    ).fit(features, human)
    fitted = model.population_params_[0]
    # Skill and difficulty scale are pinned by the pass rates. Boredom shares the churn with
    # failing out, so it trades off against persistence and learning (which trade off against
    # each other and are not checked): within a factor of 2.
    assert fitted.skill_mean == pytest.approx(TRUTH.skill_mean, abs=0.25)
    assert fitted.difficulty_scale == pytest.approx(TRUTH.difficulty_scale, rel=0.3)
    assert TRUTH.boredom_mean / 2 < fitted.boredom_mean < 2 * TRUTH.boredom_mean
    predicted = model.predict(features)
    truth_model = ExtendedPredictor(population=TRUTH, n_seeds=1, n_players_predict=10_000)
    at_truth = truth_model.fit(features, human).predict(features)
    for rate in ("pass_rate", "churn_rate"):
        fit_mse = np.mean((predicted[rate].to_numpy() - human[rate].to_numpy()) ** 2)
        truth_mse = np.mean((at_truth[rate].to_numpy() - human[rate].to_numpy()) ** 2)
        assert fit_mse < 3 * truth_mse + 0.02 * human[rate].var(), rate


def test_predictions_average_one_fit_per_seed_and_are_reproducible():
    _, _, features, human = simulated_sequence(8, 2000)
    kwargs = dict(n_seeds=2, n_players_fit=300, max_evaluations=20, n_players_predict=2000)
    first = ExtendedPredictor(**kwargs).fit(features, human)
    assert len(first.population_params_) == 2
    assert len(first.population_table()) == 2
    second = ExtendedPredictor(**kwargs).fit(features, human)
    pd.testing.assert_frame_equal(first.predict(features), second.predict(features))


def test_simulation_uses_common_random_numbers_with_or_without_cache():
    d = simulate_difficulty(20, seed=1)
    cached = PopulationSimulator(20, 2000, seed=5, cache=True)
    a = cached.run(d, TRUTH)
    b = cached.run(d, TRUTH)
    c = simulate_population(d, TRUTH, 2000, seed=5)
    np.testing.assert_array_equal(a.pass_rate, b.pass_rate)
    np.testing.assert_array_equal(a.churn_rate, c.churn_rate)


def test_survivors_of_one_level_are_the_players_of_the_next():
    d = simulate_difficulty(20, seed=2)
    result = simulate_population(d, TRUTH, 5000, seed=0)
    stayed = np.round(result.players[:-1] * (1 - result.churn_rate[:-1]))
    np.testing.assert_array_equal(stayed, result.players[1:])


def test_without_boredom_and_with_endless_persistence_nobody_churns_on_easy_levels():
    params = PopulationParams(
        skill_mean=3.0, boredom_mean=1e-6, persistence_mean=100.0, learning_rate=0.5
    )
    result = simulate_population(np.full(10, -1.0), params, 3000, seed=0)
    assert result.churn_rate.max() < 1e-3
    assert result.pass_rate.min() > 0.99


def test_batched_simulation_equals_separate_runs():
    d = simulate_difficulty(15, seed=4)
    simulator = PopulationSimulator(15, 1500, seed=2)
    params = [
        TRUTH,
        PopulationParams(skill_mean=-0.5, learning_rate=0.3, persistence_mean=3.0),
        PopulationParams(difficulty_scale=2.0, boredom_mean=0.05, persistence_shape=1.0),
    ]
    for batched, p in zip(simulator.run_many(d, params), params, strict=True):
        single = simulator.run(d, p)
        for field in ("players", "pass_rate", "churn_rate", "pass_rate_se", "churn_rate_se"):
            # Bit for bit: a candidate's loss must not depend on which batch it was in.
            np.testing.assert_array_equal(getattr(batched, field), getattr(single, field))


def plain_simulation(simulator: PopulationSimulator, d: np.ndarray, p: PopulationParams):
    """The model written as a loop over players and attempts, on the simulator's dice.

    Attempt ``k = 0, 1, ...`` of a level passes when ``noise_k + g k > gap`` in float32, ``gap``
    the noise needed before any failure: the skill grows by ``g`` per failure. No blocks.
    """
    skill, allowed, boredom = (a[:, 0] for a in simulator._traits([p]))
    g = np.float32(p.learning_rate)
    alive = np.ones(simulator.n_players, dtype=bool)
    pass_rate, churn_rate = [], []
    for level in range(len(d)):
        first, _ = simulator.dice.first_attempts(level)
        threshold = np.float32(p.difficulty_scale * d[level])
        rates, churned = [], 0
        for i in np.flatnonzero(alive):
            gap, passed, k = np.float32(threshold - skill[i]), False, 0
            while k < allowed[i]:
                if k < simulator.first_block:
                    noise = first[k, i]
                else:
                    noise = simulator.dice.later_noise(level, np.array([i]), k, 1)[0, 0]
                if noise + g * np.float32(k) > gap:
                    passed = True
                    break
                k += 1
            rates.append(1.0 / (k + 1) if passed else 0.0)
            if not passed or simulator.dice.boredom_draw(level)[i] < boredom[i]:
                churned += 1
                alive[i] = False
        total = 0.0
        for rate in rates:  # in player order
            total += rate
        pass_rate.append(total / len(rates))
        churn_rate.append(churned / len(rates))
    return np.array(pass_rate), np.array(churn_rate)


@pytest.mark.parametrize("learning_rate", [0.02, 0.4])
def test_vectorised_simulation_equals_the_model_played_player_by_player(learning_rate):
    # Hard levels and persistent players, so that attempts reach the hashed blocks (>= 8); a
    # large learning rate makes a block's later attempts the likelier passes, so a pruning
    # bound that ignored the learning within a block would lose passes.
    d = np.array([0.5, 2.5, -1.0, 3.0, 1.5, 5.0, 0.0])
    params = PopulationParams(persistence_mean=40.0, learning_rate=learning_rate, boredom_mean=0.05)
    for cache in (True, False):
        simulator = PopulationSimulator(len(d), 300, seed=11, cache=cache)
        result = simulator.run(d, params)
        pass_rate, churn_rate = plain_simulation(simulator, d, params)
        np.testing.assert_array_equal(result.pass_rate, pass_rate)
        np.testing.assert_array_equal(result.churn_rate, churn_rate)


def test_a_players_chance_to_pass_grows_with_each_failed_attempt():
    # One hard level, a large learning rate, and every player allowed exactly m + 1 attempts
    # (persistence_shape 1e4: persistence m + 1/2 +- 0.01). Without boredom the churn is the
    # share failing attempts 0 .. m, so runs with m = 0 .. 8 on the same dice give the
    # survival S(k) of one cohort and the pass share of attempt k among those who reach it,
    # h_k = 1 - S(k + 1) / S(k), across the block boundary at attempt 4.
    n, g = 40_000, 0.5
    simulator = PopulationSimulator(1, n, seed=3)
    difficulty = np.array([1.0])
    survival = [1.0]
    for m in range(9):
        params = PopulationParams(
            skill_mean=-1.5,
            skill_sd=0.5,
            difficulty_scale=0.9,
            learning_rate=g,
            persistence_mean=m + 0.5,
            persistence_shape=1e4,
            boredom_mean=1e-9,
        )
        survival.append(simulator.run(difficulty, params).churn_rate[0])
    survival = np.array(survival)
    reached = n * survival[:-1]
    hazard = 1 - survival[1:] / survival[:-1]
    se = np.sqrt(hazard * (1 - hazard) / reached)
    # Neighbouring shares share no attempt: the difference's se adds the two in quadrature.
    rise = np.diff(hazard) / np.sqrt(se[1:] ** 2 + se[:-1] ** 2)
    assert rise.min() > -3, rise
    # The model's hazard, by quadrature over skill s ~ Normal(-1.5, 0.5) of the survivors:
    # h_k = E[S_k(s) p_k(s)] / E[S_k(s)], p_k(s) = Phi(s + g k - 0.9), S_k = prod (1 - p_j).
    z, w = np.polynomial.hermite_e.hermegauss(80)
    p_k = stats.norm.cdf(-1.5 + 0.5 * z[None, :] + g * np.arange(9)[:, None] - 0.9)
    s_k = np.cumprod(np.vstack([np.ones_like(z), 1 - p_k[:-1]]), axis=0)
    expected = (s_k * p_k) @ w / (s_k @ w)
    assert np.all(np.diff(expected) > 0)
    # 9 comparisons, |z| < 4 fails by chance with probability about 9 * 6e-5.
    assert np.abs((hazard - expected) / se).max() < 4, (hazard, expected, se)


def test_fit_is_the_same_for_any_number_of_worker_processes():
    _, _, features, human = simulated_sequence(10, 2000)
    kwargs = dict(n_seeds=3, n_players_fit=300, max_evaluations=20, n_players_predict=1000)
    alone = ExtendedPredictor(**kwargs, n_jobs=1).fit(features, human)
    for n_jobs in (2, 3):
        shared = ExtendedPredictor(**kwargs, n_jobs=n_jobs).fit(features, human)
        assert alone.fit_history_ == shared.fit_history_
        pd.testing.assert_frame_equal(alone.population_table(), shared.population_table())
    pd.testing.assert_frame_equal(alone.predict(features), shared.predict(features))
    # The seeds' strategies run side by side, yet each is the fit of its seed on its own.
    kwargs["n_seeds"] = 1
    last = ExtendedPredictor(**kwargs, random_state=2, n_jobs=1).fit(features, human)
    assert last.fit_history_ == alone.fit_history_[2:]
