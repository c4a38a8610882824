"""Neural networks for PPO: observation encoders, the actor-critic, and masked action sampling.

Observations are dicts ``{"image": (B, H, W, C) uint8, "vector": (B, D) float32}``: the
84 x 84 x 3 RGB frame of the paper (Section 4.1) or the game's compact grid, plus the vector of
goals and moves left. Actions are the 32 x 32 = 1024 taps; the environment's mask says which
taps hit a valid group or booster.
"""

from __future__ import annotations

import torch
from torch import nn
from torch.distributions import Categorical

__all__ = ["ActorCritic", "Encoder", "MaskedCategorical", "masked_logits"]

#: Logit given to masked actions: finite, so entropies and log-probabilities stay NaN-free,
#: and low enough that ``exp`` underflows to exactly 0 in float32.
MASKED_LOGIT = -1e9


def masked_logits(logits: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """``logits`` with every action where ``mask`` is False set to :data:`MASKED_LOGIT`."""
    return logits.masked_fill(~mask.bool(), MASKED_LOGIT)


class MaskedCategorical(Categorical):
    """A categorical over the legal actions only: masked actions get probability exactly 0,
    so they are never sampled and add nothing to the entropy."""

    def __init__(self, logits: torch.Tensor, mask: torch.Tensor) -> None:
        # No argument validation: it re-checks the logits on every call, a per-step cost.
        super().__init__(logits=masked_logits(logits, mask), validate_args=False)


def _layer(module: nn.Module, gain: float = 2**0.5) -> nn.Module:
    # Orthogonal initialisation with zero biases: a PPO implementation detail (CleanRL).
    nn.init.orthogonal_(module.weight, gain)
    nn.init.zeros_(module.bias)
    return module


class Encoder(nn.Module):
    """Image CNN and vector MLP, concatenated and projected to ``hidden`` features.

    ``rgb``: ``image_shape = (84, 84, 3)`` uint8, channels last; the ML-Agents "simple" visual
    encoder (conv 16 8x8/4, conv 32 4x4/2), pixels scaled to [0, 1]. ``compact``:
    ``image_shape = (C, H, W)`` float, channels first (the game's occupancy grid); a 3x3
    convolution at the grid's resolution (one bubble per cell) and a strided one, values used
    as given.
    """

    def __init__(
        self, image_shape: tuple[int, int, int], vector_dim: int, hidden: int, obs_mode: str
    ) -> None:
        super().__init__()
        self.channels_last = obs_mode == "rgb"
        h, w, c = image_shape if self.channels_last else (*image_shape[1:], image_shape[0])
        self.scale = 1.0 / 255.0 if obs_mode == "rgb" else 1.0
        if obs_mode == "rgb":
            self.cnn = nn.Sequential(
                _layer(nn.Conv2d(c, 16, 8, stride=4)),
                nn.ReLU(),
                _layer(nn.Conv2d(16, 32, 4, stride=2)),
                nn.ReLU(),
                nn.Flatten(),
            )
        else:
            self.cnn = nn.Sequential(
                _layer(nn.Conv2d(c, 16, 3, padding=1)),
                nn.ReLU(),
                _layer(nn.Conv2d(16, 32, 3, stride=2, padding=1)),
                nn.ReLU(),
                nn.Flatten(),
            )
        with torch.no_grad():
            n_flat = self.cnn(torch.zeros(1, c, h, w)).shape[1]
        self.project = nn.Sequential(_layer(nn.Linear(n_flat + vector_dim, hidden)), nn.ReLU())

    def forward(self, image: torch.Tensor, vector: torch.Tensor) -> torch.Tensor:
        x = image.permute(0, 3, 1, 2) if self.channels_last else image
        x = x.float() * self.scale
        return self.project(torch.cat([self.cnn(x), vector.float()], dim=1))


class ActorCritic(nn.Module):
    """Shared encoder, a policy head of ``n_actions`` logits and a value head."""

    def __init__(
        self,
        image_shape: tuple[int, int, int],
        vector_dim: int,
        n_actions: int,
        hidden: int = 256,
        obs_mode: str = "compact",
    ) -> None:
        super().__init__()
        self.encoder = Encoder(image_shape, vector_dim, hidden, obs_mode)
        self.policy = _layer(nn.Linear(hidden, n_actions), gain=0.01)
        self.value = _layer(nn.Linear(hidden, 1), gain=1.0)

    def forward(self, image: torch.Tensor, vector: torch.Tensor):
        """``(logits (B, n_actions), value (B,))``."""
        z = self.encoder(image, vector)
        return self.policy(z), self.value(z).squeeze(-1)

    def act(self, image, vector, mask, action: torch.Tensor | None = None):
        """Sample (or score) actions: ``(action, log_prob, entropy, value)``, each ``(B,)``."""
        logits, value = self(image, vector)
        dist = MaskedCategorical(logits, mask)
        if action is None:
            action = dist.sample()
        return action, dist.log_prob(action), dist.entropy(), value
