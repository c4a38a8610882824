"""Neural networks for PPO: observation encoders, the actor-critic, and masked action sampling.

Observations are dicts ``{"image": (B, H, W, C) uint8, "vector": (B, D) float32}``: the
84 x 84 x 3 RGB frame of the paper (Section 4.1) or the game's compact grid, plus the vector of
goals and moves left. Actions are the 32 x 32 = 1024 taps; the environment's mask says which
taps hit a valid group or booster.
"""

from __future__ import annotations

import math

import numpy as np

from . import _extras  # noqa: F401  (first: without torch, one error naming the extra)

# isort: split
import torch
from torch import nn
from torch.distributions import Categorical

__all__ = [
    "POLICY_HEADS",
    "ActorCritic",
    "Encoder",
    "MaskedCategorical",
    "NumpyPolicyHead",
    "SpatialPolicy",
    "masked_logits",
]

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
        self.input_shape = (c, h, w)  # channels first, as the CNN sees it
        with torch.no_grad():
            n_flat = self.cnn(torch.zeros(1, c, h, w)).shape[1]
        self.project = nn.Sequential(_layer(nn.Linear(n_flat + vector_dim, hidden)), nn.ReLU())

    def forward(self, image: torch.Tensor, vector: torch.Tensor) -> torch.Tensor:
        x = image.permute(0, 3, 1, 2) if self.channels_last else image
        x = x.float() * self.scale
        return self.project(torch.cat([self.cnn(x), vector.float()], dim=1))


class SpatialPolicy(nn.Module):
    """Tap logits from the compact grid, one per grid cell, shared by the cell's taps.

    The goal vector is broadcast over the grid as extra input channels, then three 3 x 3
    convolutions (32 channels, ReLU; a 7 x 7 receptive field, enough to see a group and its
    neighbours) and a 1 x 1 convolution give one logit per cell; tap ``(r, c)`` of the
    ``T x T`` taps takes the logit of cell ``(r // f, c // f)``, ``f = T / grid`` (the compact
    grid covers the playfield as the taps do). A dense head from a pooled encoding has to
    learn each of the 1 024 taps' meaning by itself; this one learns what makes a good tap
    once and applies it everywhere (the spatial action heads of grid games, e.g. Vinyals et
    al. 2017's StarCraft II agents).
    """

    def __init__(
        self, image_shape: tuple[int, int, int], vector_dim: int, n_actions: int, width: int = 32
    ) -> None:
        super().__init__()
        c, h, w = image_shape
        taps = math.isqrt(n_actions)
        if taps * taps != n_actions or taps % h or taps % w or taps // h != taps // w:
            raise ValueError(
                f"a spatial policy head needs square taps that are a multiple of the grid; "
                f"got {n_actions} actions over a {h} x {w} grid"
            )
        self.factor = taps // h
        self.grid_channels = c
        self.trunk = nn.Sequential(
            _layer(nn.Conv2d(c + vector_dim, width, 3, padding=1)),
            nn.ReLU(),
            _layer(nn.Conv2d(width, width, 3, padding=1)),
            nn.ReLU(),
            _layer(nn.Conv2d(width, width, 3, padding=1)),
            nn.ReLU(),
        )
        self.out = _layer(nn.Conv2d(width, 1, 1), gain=0.01)  # near-uniform at the start

    def forward(self, image: torch.Tensor, vector: torch.Tensor) -> torch.Tensor:
        x = image.float()
        v = vector.float()[:, :, None, None].expand(-1, -1, *x.shape[2:])
        cells = self.out(self.trunk(torch.cat([x, v], dim=1)))[:, 0]  # (B, h, w)
        f = self.factor
        taps = cells.repeat_interleave(f, dim=1).repeat_interleave(f, dim=2)
        return taps.reshape(taps.shape[0], -1)


#: Policy heads: ``dense`` (a linear layer from the encoder's features, the first design and
#: what the RGB view uses) and ``spatial`` (:class:`SpatialPolicy`, compact view only).
POLICY_HEADS = ("dense", "spatial")


class ActorCritic(nn.Module):
    """Shared encoder with a value head, and a policy head of ``n_actions`` logits: linear on
    the encoder's features (``policy_head="dense"``) or :class:`SpatialPolicy` on the grid
    (``"spatial"``, compact observations)."""

    def __init__(
        self,
        image_shape: tuple[int, int, int],
        vector_dim: int,
        n_actions: int,
        hidden: int = 256,
        obs_mode: str = "compact",
        policy_head: str = "dense",
    ) -> None:
        super().__init__()
        if policy_head not in POLICY_HEADS:
            raise ValueError(f"policy_head is {policy_head!r}; expected one of {POLICY_HEADS}")
        if policy_head == "spatial" and obs_mode != "compact":
            raise ValueError("the spatial policy head reads the compact grid (obs_mode='compact')")
        self.policy_head = policy_head
        self.encoder = Encoder(image_shape, vector_dim, hidden, obs_mode)
        if policy_head == "spatial":
            self.policy = SpatialPolicy(image_shape, vector_dim, n_actions)
        else:
            self.policy = _layer(nn.Linear(hidden, n_actions), gain=0.01)
        self.value = _layer(nn.Linear(hidden, 1), gain=1.0)

    def forward(self, image: torch.Tensor, vector: torch.Tensor):
        """``(logits (B, n_actions), value (B,))``."""
        z = self.encoder(image, vector)
        logits = self.policy(image, vector) if self.policy_head == "spatial" else self.policy(z)
        return logits, self.value(z).squeeze(-1)

    def act(self, image, vector, mask, action: torch.Tensor | None = None):
        """Sample (or score) actions: ``(action, log_prob, entropy, value)``, each ``(B,)``."""
        logits, value = self(image, vector)
        dist = MaskedCategorical(logits, mask)
        if action is None:
            action = dist.sample()
        return action, dist.log_prob(action), dist.entropy(), value


class _Conv:
    """One ``relu(conv2d)`` layer for one image ``(C, H, W)`` as a gather and a matrix
    product: im2col, a product by ``weight`` ``(O, C k k + 1)`` (bias folded in as a last
    column against a row of ones) and a ``maximum``; ``(O, H', W')`` float32.

    The im2col matrix ``cols[(c, i, j), q] = padded[c, s y + i, s x + j]`` is one copy from a
    strided view of the zero-padded input, both made once per input shape. At stride 1 the
    padded rows are ``W + p`` wide (a row's right padding is the next row's left padding) and
    stored end to end, and the output positions ``q = y (W + p) + x`` run over that width too
    (the extra ``W + p - W'`` outputs of each row are computed and dropped): each row of
    ``cols`` is one contiguous slice of the flat padded channel, ``C k k`` runs of
    ``H' (W + p)`` floats, where the windows of every output were ``C k k H'`` runs of ``W'``
    (64-byte runs on the 16 x 16 grid: the copy took a quarter of a forward). Each output is
    the same dot product over ``(c, i, j)`` either way, so the logits do not change."""

    def __init__(
        self,
        weight: np.ndarray,
        bias: np.ndarray,
        stride: int,
        pad: int,
        workspace: dict | None = None,
    ) -> None:
        self.out, self.c, self.k = weight.shape[0], weight.shape[1], weight.shape[2]
        self.weight = np.concatenate([weight.reshape(self.out, -1), bias[:, None]], axis=1)
        self.stride, self.pad = stride, pad
        # Layers of one network run one after another: they share scratch arrays of equal
        # shape (a smaller working set for the cache).
        self.workspace = {} if workspace is None else workspace
        self.shape: tuple[int, ...] | None = None

    def _prepare(self, shape: tuple[int, ...]) -> None:
        c, h, w = shape
        k, s, p = self.k, self.stride, self.pad
        hp = h + 2 * p
        ho, wo = (hp - k) // s + 1, (w + 2 * p - k) // s + 1
        row = w + p if s == 1 else w + 2 * p  # a padded row as stored
        # The last windows read k - 1 floats past the last padded row: a zero tail.
        flat = self._scratch("padded", (c, hp * row + k - 1), 0.0)
        self.padded = flat[:, : hp * row].reshape(c, hp, row)  # a view; padding stays 0
        sc, sy, sx = self.padded.strides
        width = row if s == 1 else wo  # outputs computed per row
        self.cols = self._scratch("cols", (c * k * k + 1, ho * width), 1.0)  # last row: bias
        self.cols_view = self.cols[:-1].reshape(c, k, k, ho * width)
        if s == 1:  # (c, k, k, ho row)
            windows_strides: tuple[int, ...] = (sc, sy, sx, sx)
        else:  # (c, k, k, ho, wo)
            self.cols_view = self.cols_view.reshape(c, k, k, ho, wo)
            windows_strides = (sc, sy, sx, sy * s, sx * s)
        self.windows = np.lib.stride_tricks.as_strided(  # read-only use
            flat, self.cols_view.shape, windows_strides, writeable=False
        )
        self.interior = self.padded[:, p : p + h, p : p + w]
        self.result = np.empty((self.out, ho * width), dtype=np.float32)
        self.valid = self.result.reshape(self.out, ho, width)[:, :, :wo]  # (O, H', W') view
        self.shape = shape

    def _scratch(self, name: str, shape: tuple[int, ...], fill: float) -> np.ndarray:
        """A float32 array of ``shape`` filled with ``fill``, shared with the workspace's
        other layers. Only parts that every call rewrites are written (the interior of the
        padded input, all but the last row of ``cols``), so sharing keeps the fill."""
        key = (name, shape)
        if key not in self.workspace:
            self.workspace[key] = np.full(shape, fill, dtype=np.float32)
        return self.workspace[key]

    def __call__(self, x: np.ndarray, add: np.ndarray | None = None) -> np.ndarray:
        """``relu(conv(x) + add)``, ``add`` ``(O, H' W')`` (or ``None``) before the ReLU; a view
        of this layer's buffer, overwritten by its next call."""
        if x.shape != self.shape:
            self._prepare(x.shape)
        self.interior[...] = x
        np.copyto(self.cols_view, self.windows)
        np.matmul(self.weight, self.cols, out=self.result)
        if add is not None:
            self.valid += add.reshape(self.valid.shape)
        np.maximum(self.result, 0.0, out=self.result)  # the dropped columns too: contiguous
        return self.valid


class NumpyPolicyHead:
    """The policy logits of an :class:`ActorCritic` for one observation, in numpy float32.

    Same function as ``ActorCritic(image[None], vector[None])[0][0]`` (to float32 rounding,
    ~1e-6 relative), without torch's per-module call overhead, which is what a DRL rollout
    move of tree search pays (Sec. 5.1.1: every rollout move is sampled from the policy). The
    value head is not computed. For the spatial head, :meth:`cells` gives the cell logits
    that the taps repeat (what the rollout policy reads).
    """

    def __init__(self, agent: ActorCritic) -> None:
        def arr(t: torch.Tensor) -> np.ndarray:
            return np.ascontiguousarray(t.detach().cpu().numpy(), dtype=np.float32)

        self.spatial = agent.policy_head == "spatial"
        if self.spatial:  # SpatialPolicy: the trunk's convolutions, then a 1 x 1 one
            head = agent.policy
            convs = [m for m in head.trunk if isinstance(m, nn.Conv2d)]
            first = convs[0]
            n_grid = head.grid_channels
            # The first convolution reads the grid's channels and the goal vector broadcast
            # over the grid. A constant channel's convolution is the vector entry times a
            # fixed response (the kernel summed over the taps inside the zero-padded border),
            # so the vector's share is one (D,) x (D, O K) product with the K distinct
            # responses precomputed (interior, edges, corners: 9 for a 3 x 3 kernel), spread
            # to the positions, and the im2col product covers the grid's channels only: 12 of
            # the 32 input channels of the ladder policy.
            workspace: dict = {}
            self.grid_conv = _Conv(
                arr(first.weight[:, :n_grid]),
                arr(first.bias),
                int(first.stride[0]),
                int(first.padding[0]),
                workspace,
            )
            self._vector_weight = first.weight[:, n_grid:].detach()
            self._vector_conv = (first.stride, first.padding)
            self._vector_response: tuple[np.ndarray, np.ndarray] | None = None
            self.convs = [
                _Conv(arr(m.weight), arr(m.bias), int(m.stride[0]), int(m.padding[0]), workspace)
                for m in convs[1:]
            ]
            self.out_weight = arr(head.out.weight)[:, :, 0, 0]  # (1, width)
            self.out_bias = arr(head.out.bias)
            self.factor = head.factor
            return
        enc = agent.encoder
        convs = [m for m in enc.cnn if isinstance(m, nn.Conv2d)]
        lin = enc.project[0]

        self.convs = [
            _Conv(arr(m.weight), arr(m.bias), int(m.stride[0]), int(m.padding[0])) for m in convs
        ]
        self.channels_last = enc.channels_last
        self.scale = np.float32(enc.scale)
        with torch.no_grad():
            n_flat = enc.cnn(torch.zeros(1, *enc.input_shape)).shape[1]
        w = arr(lin.weight)  # (hidden, n_flat + vector_dim)
        self.project_image = np.ascontiguousarray(w[:, :n_flat])
        self.project_vector = np.ascontiguousarray(w[:, n_flat:])
        self.project_bias = arr(lin.bias)
        self.policy_weight = arr(agent.policy.weight)  # (n_actions, hidden)
        self.policy_bias = arr(agent.policy.bias)

    def __call__(self, image: np.ndarray, vector: np.ndarray) -> np.ndarray:
        """Logits ``(n_actions,)`` float32 of one observation (``image`` as the environment
        gives it, ``vector`` ``(D,)``)."""
        if self.spatial:
            return self._spatial(image, vector)
        x = np.asarray(image)
        x = x.transpose(2, 0, 1) if self.channels_last else x
        if x.dtype != np.float32:  # the compact grid already is (astype would copy it)
            x = x.astype(np.float32)
        if self.scale != 1.0:
            x = x * self.scale
        for conv in self.convs:
            x = conv(x)
        z = self.project_image @ x.reshape(-1)
        z += self.project_vector @ np.asarray(vector, dtype=np.float32)
        z += self.project_bias
        np.maximum(z, 0.0, out=z)
        out = self.policy_weight @ z
        out += self.policy_bias
        return out

    def _vector_responses(self, height: int, width: int) -> tuple[np.ndarray, np.ndarray]:
        """The first convolution (no bias) of each vector channel set to 1 over a ``height x
        width`` grid, zero-padded like the layer: ``(D, O K)``, the ``K`` distinct responses
        (interior, edges, corners), and ``(H' W',)`` each output position's one of them."""
        d = self._vector_weight.shape[1]
        ones = torch.eye(d)[:, :, None, None].expand(d, d, height, width)
        stride, padding = self._vector_conv
        with torch.no_grad():
            out = torch.nn.functional.conv2d(
                ones, self._vector_weight, stride=stride, padding=padding
            )
        o = out.shape[1]
        by_position = out.reshape(d * o, -1).numpy().T  # (H' W', D O)
        kinds, kind = np.unique(by_position, axis=0, return_inverse=True)
        response = kinds.reshape(-1, d, o).transpose(1, 2, 0).reshape(d, -1)  # (D, O K)
        return np.ascontiguousarray(response, dtype=np.float32), kind.reshape(-1)

    def cells(self, image: np.ndarray, vector: np.ndarray) -> np.ndarray:
        """The spatial head's cell logits ``(H, W)`` float32 of one observation (tap ``(r,
        c)`` takes cell ``(r // factor, c // factor)``); ``image`` the ``(C, H, W)`` grid."""
        grid = np.asarray(image, dtype=np.float32)
        v = np.asarray(vector, dtype=np.float32)
        if self._vector_response is None or self.grid_conv.shape != grid.shape:
            self._vector_response = self._vector_responses(*grid.shape[1:])
        response, kind = self._vector_response
        add = np.take((v @ response).reshape(self.grid_conv.out, -1), kind, axis=1)
        x = self.grid_conv(grid, add=add)  # (O, H' W') added before the ReLU
        for conv in self.convs:
            x = conv(x)
        last = self.convs[-1] if self.convs else self.grid_conv
        # The 1 x 1 convolution on the last layer's whole buffer (its dropped columns too,
        # contiguous: no copy), then the valid outputs.
        cells = (self.out_weight @ last.result)[0].reshape(last.valid.shape[1], -1)
        cells = cells[:, : last.valid.shape[2]] + self.out_bias[0]
        return cells

    def _spatial(self, image: np.ndarray, vector: np.ndarray) -> np.ndarray:
        f = self.factor
        return np.repeat(np.repeat(self.cells(image, vector), f, axis=0), f, axis=1).reshape(-1)
