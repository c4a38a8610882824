"""PPO with ICM curiosity and action masking, readable top to bottom (after CleanRL's ppo.py).

One update: collect ``buffer_size`` steps from ``n_envs`` environments (``horizon`` steps each),
add the ICM curiosity reward, compute GAE advantages, then ``epochs`` passes of minibatch
gradient steps on the clipped surrogate, the value loss, the entropy bonus and the ICM loss.
The hyperparameters are the paper's (Section 4.1, ML-Agents conventions); the rest are
ML-Agents' or CleanRL's defaults, marked as such.

One policy learns the whole ladder by default (a level is sampled for each episode); give one
level to train the paper's per-level policy. Checkpoints (see :mod:`.checkpoint`) are written
every ``checkpoint_every`` updates, and training resumes from the last one.
"""

from __future__ import annotations

import csv
import time
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np

from . import _extras  # noqa: F401  (first: without torch, one error naming the extra)

# isort: split
import torch
from torch import nn

from .checkpoint import CheckpointError, build_agent, load_checkpoint, save_checkpoint
from .games import game_named
from .icm import ICM
from .ppo_losses import clipped_policy_loss, entropy_bonus, gae, value_loss
from .vec_env import EnvSpec, VecEnv

__all__ = ["PPOConfig", "plot_curve", "train_ppo", "untrained_checkpoint"]


@dataclass
class PPOConfig:
    """PPO hyperparameters; defaults are the paper's (Sec. 4.1) unless marked otherwise."""

    total_steps: int = 2_000_000  # env steps to train for (ours; the paper trained for days)
    buffer_size: int = 10_240  # Sec. 4.1: experience per update
    minibatch_size: int = 1_024  # Sec. 4.1: batch size
    horizon: int = 1_024  # Sec. 4.1: time horizon; steps per env per update
    learning_rate: float = 3e-4  # Sec. 4.1: decayed linearly to 0
    gamma: float = 0.99  # Sec. 4.1
    gae_lambda: float = 0.95  # Sec. 4.1
    clip: float = 0.2  # Sec. 4.1: PPO clipping
    entropy_coef: float = 0.005  # Sec. 4.1
    curiosity_strength: float = 0.02  # Sec. 4.1: ICM reward scale
    epochs: int = 3  # ML-Agents default num_epoch
    value_coef: float = 0.5  # CleanRL default
    max_grad_norm: float = 0.5  # CleanRL default
    clip_value_loss: bool = True  # CleanRL detail
    normalise_advantages: bool = True  # CleanRL detail (per minibatch)
    icm_forward_weight: float = 0.2  # Pathak et al. beta
    icm_feature_dim: int = 64  # ours
    hidden: int = 256  # ours: encoder width
    policy_head: str = "auto"  # ours: "spatial" on the compact grid, "dense" on RGB (networks.py)
    torch_threads: int = 1  # 2 shared cores: one for torch, the rest for env workers
    n_workers: int = 0  # env subprocesses (0: step the envs in this process)
    seed: int = 0
    checkpoint_every: int = 5  # updates between checkpoints

    @property
    def n_envs(self) -> int:
        """Parallel environments: ``buffer_size / horizon`` (10 with the paper's values)."""
        return max(1, self.buffer_size // self.horizon)

    @classmethod
    def from_dict(cls, data: dict) -> PPOConfig:
        names = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in data.items() if k in names})


def _tensors(obs: dict[str, np.ndarray]) -> tuple[torch.Tensor, torch.Tensor]:
    return torch.as_tensor(obs["image"]), torch.as_tensor(obs["vector"], dtype=torch.float32)


def _config_record(config: PPOConfig, env: EnvSpec) -> dict:
    """``config`` as a checkpoint records it, with ``policy_head="auto"`` resolved: the spatial
    head on the blast game's compact grid, the dense one otherwise."""
    head = config.policy_head
    if head == "auto":
        spatial = env.obs_mode == "compact" and game_named(env.game).spatial_head
        head = "spatial" if spatial else "dense"
    return {**asdict(config), "policy_head": head}


def train_ppo(
    config: PPOConfig,
    env: EnvSpec,
    levels: list[int],
    out: str | Path,
    resume: bool = True,
    progress: bool = True,
) -> Path:
    """Train (or resume training) a policy; checkpoint, curve CSV and PNG go to ``out``."""
    out = Path(out)
    torch.set_num_threads(config.torch_threads)
    torch.manual_seed(config.seed)
    n_envs, horizon = config.n_envs, config.horizon
    envs = VecEnv(env, levels, n_envs, config.n_workers, seed=config.seed)
    obs, mask = envs.reset()
    image_shape, vector_dim, n_actions = (
        obs["image"].shape[1:],
        obs["vector"].shape[1],
        mask.shape[1],
    )
    meta = {
        "config": _config_record(config, env),
        "env": env.to_dict(),
        "levels": [lv if isinstance(lv, int) else str(getattr(lv, "name", lv)) for lv in levels],
        "image_shape": list(image_shape),
        "vector_dim": int(vector_dim),
        "n_actions": int(n_actions),
    }
    agent = build_agent(meta)
    icm = ICM(
        image_shape,
        vector_dim,
        n_actions,
        env.obs_mode,
        config.icm_feature_dim,
        config.curiosity_strength,
        config.icm_forward_weight,
    )
    use_icm = config.curiosity_strength > 0  # strength 0 switches curiosity off entirely
    params = list(agent.parameters()) + list(icm.parameters())
    optimizer = torch.optim.Adam(params, lr=config.learning_rate, eps=1e-5)
    global_step, update, episodes = 0, 0, 0
    if resume and (out / "model.pt").is_file():
        saved, state = load_checkpoint(out)
        if saved.get("env") != meta["env"]:
            # Resuming on another game (move budget, fidelity, observation) would splice two
            # trainings into one curve and one checkpoint without a trace.
            raise CheckpointError(
                f"{out}: the checkpoint was trained on env {saved.get('env')}, this run asks "
                f"for {meta['env']}; pass --fresh (train_ppo(resume=False)) to start over "
                "there, or choose another --out"
            )
        agent.load_state_dict(state["agent"])
        icm.load_state_dict(state["icm"])
        optimizer.load_state_dict(state["optimizer"])
        global_step, update, episodes = state["global_step"], state["update"], state["episodes"]
    _truncate_curve(out, update)  # without a checkpoint: update 0, a fresh curve
    num_updates = max(1, config.total_steps // (n_envs * horizon))

    # Rollout storage, (T, N, ...): one row per step of every environment.
    images = torch.zeros((horizon, n_envs, *image_shape), dtype=torch.as_tensor(obs["image"]).dtype)
    vectors = torch.zeros((horizon, n_envs, vector_dim))
    masks = torch.zeros((horizon, n_envs, n_actions), dtype=torch.bool)
    actions = torch.zeros((horizon, n_envs), dtype=torch.long)
    log_probs, rewards, dones, values = (torch.zeros((horizon, n_envs)) for _ in range(4))
    recent: list[dict] = []  # finished episodes since the last log row
    bar = _progress(progress, config.total_steps, global_step)
    start, start_step = time.perf_counter(), global_step
    try:
        while update < num_updates:
            # Linear decay of the learning rate to 0 over training (Sec. 4.1).
            for group in optimizer.param_groups:
                group["lr"] = config.learning_rate * (1.0 - update / num_updates)
            for t in range(horizon):
                image, vector = _tensors(obs)
                m = torch.as_tensor(mask)
                images[t], vectors[t], masks[t] = image, vector, m
                with torch.no_grad():
                    action, log_prob, _, value = agent.act(image, vector, m)
                actions[t], log_probs[t], values[t] = action, log_prob, value
                obs, reward, done, mask, finished = envs.step(action.numpy())
                rewards[t], dones[t] = torch.as_tensor(reward), torch.as_tensor(done)
                recent += finished
                episodes += len(finished)
            global_step += n_envs * horizon
            next_image, next_vector = _tensors(obs)

            # Curiosity (Sec. 4.1): the ICM reward of each transition. A transition that ended
            # an episode has no next observation here (the env already reset), so it gets none.
            flat = lambda x: x.reshape(-1, *x.shape[2:])  # noqa: E731
            following_images = torch.cat([images[1:], next_image[None]])
            following_vectors = torch.cat([vectors[1:], next_vector[None]])
            with torch.no_grad():
                intrinsic = torch.zeros_like(rewards)
                if use_icm:
                    intrinsic = icm.intrinsic_reward(
                        (flat(images), flat(vectors)),
                        (flat(following_images), flat(following_vectors)),
                        flat(actions),
                    ).reshape(horizon, n_envs) * (1.0 - dones)
                last_value = agent(next_image, next_vector)[1]
            advantages, returns = gae(
                rewards + intrinsic, values, dones, last_value, config.gamma, config.gae_lambda
            )

            b_img, b_vec, b_next_img, b_next_vec = (
                flat(images),
                flat(vectors),
                flat(following_images),
                flat(following_vectors),
            )
            b_mask, b_act, b_logp = flat(masks), flat(actions), flat(log_probs)
            b_adv, b_ret, b_val, b_live = (
                flat(advantages),
                flat(returns),
                flat(values),
                1.0 - flat(dones),
            )
            stats = []
            for _ in range(config.epochs):
                for idx in torch.randperm(b_act.shape[0]).split(config.minibatch_size):
                    _, new_logp, entropy, new_value = agent.act(
                        b_img[idx], b_vec[idx], b_mask[idx], b_act[idx]
                    )
                    adv = b_adv[idx]
                    if config.normalise_advantages:
                        adv = (adv - adv.mean()) / (adv.std() + 1e-8)
                    pg = clipped_policy_loss(new_logp, b_logp[idx], adv, config.clip)
                    vl = value_loss(
                        new_value,
                        b_val[idx],
                        b_ret[idx],
                        config.clip if config.clip_value_loss else None,
                    )
                    ent = entropy_bonus(entropy)
                    icm_loss = inv_loss = fwd_loss = torch.zeros(())
                    if use_icm:
                        icm_loss, inv_loss, fwd_loss = icm.loss(
                            (b_img[idx], b_vec[idx]),
                            (b_next_img[idx], b_next_vec[idx]),
                            b_act[idx],
                            b_live[idx],
                        )
                    loss = pg + config.value_coef * vl - config.entropy_coef * ent + icm_loss
                    optimizer.zero_grad()
                    loss.backward()
                    nn.utils.clip_grad_norm_(params, config.max_grad_norm)
                    optimizer.step()
                    stats.append(
                        [pg.item(), vl.item(), ent.item(), inv_loss.item(), fwd_loss.item()]
                    )
            update += 1

            sps = (global_step - start_step) / (time.perf_counter() - start)
            row = _curve_row(
                update,
                global_step,
                episodes,
                recent,
                stats,
                intrinsic,
                sps,
                optimizer.param_groups[0]["lr"],
            )
            _append_curve(out, row)
            recent = []
            if bar is not None:
                bar.update(n_envs * horizon)
                bar.set_postfix(
                    pass_rate=row["pass_rate"], ret=row["episode_return"], sps=f"{sps:.0f}"
                )
            if update % config.checkpoint_every == 0 or update == num_updates:
                state = {
                    "agent": agent.state_dict(),
                    "icm": icm.state_dict(),
                    "optimizer": optimizer.state_dict(),
                    "global_step": global_step,
                    "update": update,
                    "episodes": episodes,
                }
                save_checkpoint(out, meta, state)
                plot_curve(out)
    finally:
        envs.close()
        if bar is not None:
            bar.close()
    return out


def _progress(enabled: bool, total: int, initial: int):
    if not enabled:
        return None
    from tqdm.auto import tqdm

    return tqdm(total=total, initial=initial, unit="step", unit_scale=True, desc="ppo")


CURVE_COLUMNS = [
    "update",
    "global_step",
    "episodes",
    "episode_return",
    "pass_rate",
    "goals_cleared_pct",
    "policy_loss",
    "value_loss",
    "entropy",
    "inverse_loss",
    "forward_loss",
    "intrinsic_reward",
    "steps_per_s",
    "learning_rate",
]


def _curve_row(update, global_step, episodes, recent, stats, intrinsic, sps, lr) -> dict:
    means = np.mean(stats, axis=0) if stats else [np.nan] * 5
    mean = lambda key: float(np.mean([e[key] for e in recent])) if recent else float("nan")  # noqa: E731
    return dict(
        zip(
            CURVE_COLUMNS,
            [
                update,
                global_step,
                episodes,
                mean("return"),
                mean("passed"),
                mean("goals_cleared_pct"),
                *map(float, means),
                float(intrinsic.mean()),
                float(sps),
                float(lr),
            ],
            strict=True,
        )
    )


def _truncate_curve(out: Path, update: int) -> None:
    # Rows logged after the last checkpoint are redone on resume: drop them.
    path = out / "curve.csv"
    if path.is_file():
        with path.open() as f:
            rows = [r for r in csv.DictReader(f) if int(r["update"]) <= update]
        with path.open("w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=CURVE_COLUMNS)
            writer.writeheader()
            writer.writerows(rows)


def _append_curve(out: Path, row: dict) -> None:
    out.mkdir(parents=True, exist_ok=True)
    path = out / "curve.csv"
    new = not path.is_file()
    with path.open("a", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=CURVE_COLUMNS)
        if new:
            writer.writeheader()
        writer.writerow(row)


def plot_curve(out: str | Path) -> Path:
    """Plot ``curve.csv`` (pass rate, return, losses against env steps) to ``curve.png``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import pandas as pd

    out = Path(out)
    curve = pd.read_csv(out / "curve.csv")
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.2))
    axes[0].plot(curve["global_step"], curve["pass_rate"])
    axes[0].set(xlabel="env steps", ylabel="pass rate (training episodes)")
    axes[1].plot(curve["global_step"], curve["episode_return"])
    axes[1].set(xlabel="env steps", ylabel="episode return (extrinsic)")
    for name in ("policy_loss", "value_loss", "forward_loss"):
        axes[2].plot(curve["global_step"], curve[name], label=name)
    axes[2].set(xlabel="env steps", yscale="symlog")
    axes[2].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "curve.png", dpi=100)
    plt.close(fig)
    return out / "curve.png"


def untrained_checkpoint(
    out: str | Path, env: EnvSpec, level, config: PPOConfig | None = None, seed: int = 0
) -> Path:
    """A checkpoint of a freshly initialised policy for ``env`` (shapes read from ``level``):
    what benchmarks time and tests play with when no trained policy is at hand."""
    config = config or PPOConfig()
    torch.manual_seed(seed)
    probe = env.make(level, 0)
    obs, info = probe.reset(seed=0)
    image_shape, vector_dim = np.asarray(obs["image"]).shape, np.asarray(obs["vector"]).shape[0]
    meta = {
        "config": _config_record(config, env),
        "env": env.to_dict(),
        "levels": [],
        "image_shape": list(image_shape),
        "vector_dim": int(vector_dim),
        "n_actions": int(np.asarray(info["action_mask"]).shape[0]),
    }
    state = {"agent": build_agent(meta).state_dict(), "global_step": 0, "update": 0, "episodes": 0}
    save_checkpoint(out, meta, state)
    return Path(out)
