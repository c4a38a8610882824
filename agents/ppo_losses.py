"""PPO's pieces as pure functions: generalised advantage estimation and the loss terms.

Schulman et al. 2017 (PPO) and 2016 (GAE); the CleanRL implementation details are noted where
they apply.
"""

from __future__ import annotations

from . import _extras  # noqa: F401  (first: without torch, one error naming the extra)

# isort: split
import torch

__all__ = ["clipped_policy_loss", "entropy_bonus", "gae", "value_loss"]


def gae(
    rewards: torch.Tensor,
    values: torch.Tensor,
    dones: torch.Tensor,
    last_value: torch.Tensor,
    gamma: float,
    lam: float,
):
    """Generalised advantage estimates and returns.

    ``rewards, values, dones``: ``(T, N)``, where ``dones[t]`` says the episode ended with step
    ``t`` (so nothing is bootstrapped across it); ``last_value``: ``(N,)``, the value of the
    state after step ``T - 1``.

        delta_t = r_t + gamma (1 - d_t) V_{t+1} - V_t
        A_t     = delta_t + gamma lambda (1 - d_t) A_{t+1}
        R_t     = A_t + V_t

    Returns ``(advantages, returns)``, each ``(T, N)``.
    """
    advantages = torch.zeros_like(rewards)
    next_advantage = torch.zeros_like(last_value)
    next_value = last_value
    for t in reversed(range(rewards.shape[0])):
        not_done = 1.0 - dones[t].float()
        delta = rewards[t] + gamma * next_value * not_done - values[t]
        next_advantage = delta + gamma * lam * not_done * next_advantage
        advantages[t] = next_advantage
        next_value = values[t]
    return advantages, advantages + values


def clipped_policy_loss(
    new_log_prob: torch.Tensor, old_log_prob: torch.Tensor, advantages: torch.Tensor, clip: float
) -> torch.Tensor:
    """The clipped surrogate, as a loss to minimise:

    L = mean( max( -A rho, -A clip(rho, 1 - eps, 1 + eps) ) ),  rho = pi_new / pi_old.
    """
    ratio = (new_log_prob - old_log_prob).exp()
    unclipped = -advantages * ratio
    clipped = -advantages * ratio.clamp(1.0 - clip, 1.0 + clip)
    return torch.max(unclipped, clipped).mean()


def value_loss(
    new_value: torch.Tensor, old_value: torch.Tensor, returns: torch.Tensor, clip: float | None
) -> torch.Tensor:
    """``0.5 * mean(max((V - R)^2, (V_old + clip(V - V_old, -eps, eps) - R)^2))``; without
    ``clip`` the plain ``0.5 * mean((V - R)^2)`` (CleanRL's value clipping detail)."""
    squared = (new_value - returns).pow(2)
    if clip is None:
        return 0.5 * squared.mean()
    clipped_value = old_value + (new_value - old_value).clamp(-clip, clip)
    return 0.5 * torch.max(squared, (clipped_value - returns).pow(2)).mean()


def entropy_bonus(entropy: torch.Tensor) -> torch.Tensor:
    """Mean policy entropy; the loss subtracts ``entropy_coef`` times it."""
    return entropy.mean()
