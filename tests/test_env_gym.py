"""The Gymnasium interface: env_checker without warnings, vector envs, masks, budgets."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")
pytest.importorskip("pymunk")

from gymnasium.utils.env_checker import check_env  # noqa: E402
from sbi_churn.env import ENV_ID, BlastPuzzleEnv, ladder  # noqa: E402


@pytest.mark.parametrize("obs_mode", ["rgb", "compact"])
def test_env_checker_passes_without_warnings(obs_mode):
    env = gym.make(ENV_ID, level=3, obs_mode=obs_mode, render_mode="rgb_array")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)  # the checker asks for the raw env (made, so it has a spec)
    assert [str(w.message) for w in caught] == []
    obs, _info = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    assert env.render().shape == (480, 480, 3)


def test_masks_budget_and_final_info_follow_the_paper():
    env = BlastPuzzleEnv(level=ladder(5)[4], obs_mode="compact", move_budget_multiplier=4.0)
    assert env.game.move_budget == 4 * env.level.move_limit
    obs, info = env.reset(seed=1)
    assert obs["image"].shape == (12, 16, 16) and obs["vector"].shape == (20,)
    assert np.array_equal(info["action_mask"], env.action_masks())
    rng = np.random.default_rng(0)
    terminated = False
    steps = 0
    while not terminated:
        action = rng.choice(np.flatnonzero(info["action_mask"]))
        obs, _reward, terminated, truncated, info = env.step(action)
        steps += 1
        assert not truncated
    assert info["moves_used"] == steps <= info["move_budget"]
    assert {"passed", "moves_used", "move_budget", "goals_required", "goals_cleared"} <= set(info)
    assert info["passed"] or steps == info["move_budget"]


def test_reset_with_a_seed_reproduces_the_episode():
    env = BlastPuzzleEnv(level=20)
    outs = []
    for _ in range(2):
        obs, _info = env.reset(seed=42)
        frames = [obs["image"]]
        for a in (100, 500, 900):
            obs, _reward, terminated, _truncated, _info = env.step(a)
            frames.append(obs["image"])
            # An easy level can end within three taps; the episode so far must still match.
            if terminated:
                break
        outs.append(frames)
    assert all(np.array_equal(a, b) for a, b in zip(*outs, strict=True))


def test_the_env_runs_in_an_async_vector_env():
    # forkserver: forking this test process, where JAX has started threads, can deadlock. A
    # fresh worker has not imported the package, so the id names the module that registers it.
    envs = gym.vector.AsyncVectorEnv(
        [lambda: gym.make(f"sbi_churn.env:{ENV_ID}", level=1, obs_mode="compact")] * 2,
        context="forkserver",
    )
    try:
        obs, infos = envs.reset(seed=[0, 1])
        assert obs["image"].shape == (2, 12, 16, 16)
        for _ in range(3):
            masks = infos["action_mask"]
            actions = np.array([np.flatnonzero(m)[0] for m in masks])
            obs, rewards, _terminated, _truncated, infos = envs.step(actions)
        assert rewards.shape == (2,)
    finally:
        envs.close()


def test_bad_constructor_arguments_are_refused():
    with pytest.raises(ValueError, match="obs_mode"):
        BlastPuzzleEnv(level=1, obs_mode="depth")
    with pytest.raises(ValueError, match="ladder has levels"):
        BlastPuzzleEnv(level=500)
