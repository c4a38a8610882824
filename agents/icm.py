"""The Intrinsic Curiosity Module (Pathak et al. 2017), the paper's curiosity reward (Sec. 4.1).

An encoder ``phi`` maps observations to features. The *inverse model* predicts the action from
``(phi(s), phi(s'))``; its cross-entropy loss shapes ``phi`` to keep what the agent controls.
The *forward model* predicts ``phi(s')`` from ``(phi(s), onehot(a))``. The curiosity reward is
the forward model's surprise,

    r_int = strength * 0.5 * || f(phi(s), a) - phi(s') ||^2,

large for novel transitions and falling as the forward model learns them. The module's loss is
``(1 - beta) L_inverse + beta L_forward`` with ``beta = 0.2`` (Pathak et al.; ML-Agents uses the
same weights).
"""

from __future__ import annotations

from . import _extras  # noqa: F401  (first: without torch, one error naming the extra)

# isort: split
import torch
import torch.nn.functional as F
from torch import nn

from .networks import Encoder

__all__ = ["ICM"]


class ICM(nn.Module):
    """Forward and inverse models over a learned feature space.

    Parameters
    ----------
    image_shape, vector_dim, obs_mode:
        The observation, as for :class:`~sbi_churn.agents.networks.Encoder`.
    n_actions:
        Number of discrete actions (1024 taps).
    feature_dim:
        Size of ``phi``.
    strength:
        Scale of the intrinsic reward (the paper's curiosity strength, 0.02).
    forward_weight:
        ``beta``, the forward loss's share of the module's loss.
    """

    def __init__(
        self,
        image_shape,
        vector_dim: int,
        n_actions: int,
        obs_mode: str = "compact",
        feature_dim: int = 64,
        strength: float = 0.02,
        forward_weight: float = 0.2,
    ) -> None:
        super().__init__()
        self.n_actions = n_actions
        self.strength = strength
        self.forward_weight = forward_weight
        self.phi = Encoder(image_shape, vector_dim, feature_dim, obs_mode)
        self.inverse_model = nn.Sequential(
            nn.Linear(2 * feature_dim, 256), nn.ReLU(), nn.Linear(256, n_actions)
        )
        self.forward_model = nn.Sequential(
            nn.Linear(feature_dim + n_actions, 256), nn.ReLU(), nn.Linear(256, feature_dim)
        )

    def _surprise(self, obs, next_obs, action):
        # One encoder pass over both observations: half the calls, same result.
        both = self.phi(torch.cat([obs[0], next_obs[0]]), torch.cat([obs[1], next_obs[1]]))
        z, z_next = both.chunk(2)
        onehot = F.one_hot(action.long(), self.n_actions).float()
        predicted = self.forward_model(torch.cat([z, onehot], dim=1))
        # The forward loss trains the forward model, not the features (only the inverse loss
        # shapes phi), so the target is detached: otherwise phi could collapse to a constant.
        error = 0.5 * (predicted - z_next.detach()).pow(2).sum(dim=1)
        return z, z_next, error

    def loss(self, obs, next_obs, action, weight: torch.Tensor | None = None):
        """``(loss, inverse_loss, forward_loss)``; ``obs`` and ``next_obs`` are
        ``(image, vector)`` pairs of batches; ``weight`` (B,) excludes transitions (0/1)."""
        z, z_next, error = self._surprise(obs, next_obs, action)
        logits = self.inverse_model(torch.cat([z, z_next], dim=1))
        inverse = F.cross_entropy(logits, action.long(), reduction="none")
        if weight is None:
            weight = torch.ones_like(error)
        n = weight.sum().clamp_min(1.0)
        inverse_loss = (inverse * weight).sum() / n
        forward_loss = (error * weight).sum() / n
        loss = (1 - self.forward_weight) * inverse_loss + self.forward_weight * forward_loss
        return loss, inverse_loss, forward_loss

    @torch.no_grad()
    def intrinsic_reward(self, obs, next_obs, action) -> torch.Tensor:
        """``strength * 0.5 * ||f(phi(s), a) - phi(s')||^2`` per transition, ``(B,)``."""
        return self.strength * self._surprise(obs, next_obs, action)[2]
