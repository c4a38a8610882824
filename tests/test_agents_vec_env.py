"""PPO's vector of environments: the same episodes in this process and in worker processes."""

from __future__ import annotations

import numpy as np
from sbi_churn.agents.vec_env import EnvSpec, VecEnv
from toy_game import TOY


def _play(n_workers: int, steps: int = 12) -> list:
    """Reset and ``steps`` steps of 5 toy environments; everything the steps returned."""
    envs = VecEnv(EnvSpec(game=TOY), [1, 2, 3], n_envs=5, n_workers=n_workers, seed=4)
    rng = np.random.default_rng(0)
    try:
        obs, mask = envs.reset()
        out = [obs, mask]
        for _ in range(steps):
            # One valid tap per environment, drawn the same way whatever the workers.
            actions = np.array([rng.choice(np.flatnonzero(m)) for m in mask])
            obs, reward, done, mask, finished = envs.step(actions)
            out += [obs, reward, done, mask, finished]
    finally:
        envs.close()
    return out


def test_episodes_do_not_depend_on_the_number_of_worker_processes():
    alone = _play(0)
    assert any(done.any() for done in alone[4::5])  # some episode ended (and restarted)
    for n_workers in (2,):  # slices of 3 and 2 environments
        shared = _play(n_workers)
        for a, b in zip(alone, shared, strict=True):
            if isinstance(a, dict):
                assert a.keys() == b.keys()
                for key in a:
                    np.testing.assert_array_equal(a[key], b[key])
            elif isinstance(a, list):
                assert a == b
            else:
                np.testing.assert_array_equal(a, b)
