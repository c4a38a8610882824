"""PPO checkpoints: state dicts saved with ``torch.save``, loaded with ``weights_only=True``.

A checkpoint is a folder::

    config.json     the PPOConfig, the EnvSpec, and the observation/action shapes
    model.pt        {"agent": state_dict, "icm": state_dict, "optimizer": state_dict,
                     "global_step": int, "update": int, "episodes": int}
    curve.csv       the learning curve (one row per update), and curve.png

Files are written to a temporary name and renamed, so an interrupted save leaves the previous
checkpoint intact. :class:`PPOPolicy` loads one for playing (what the runner and the DRL MCTS
variants use).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from . import _extras  # noqa: F401  (first: without torch, one error naming the extra)

# isort: split
import torch

from sbi_churn.tables.errors import SbiChurnError

from .networks import ActorCritic, masked_logits

__all__ = ["PPOPolicy", "export_policy", "load_checkpoint", "save_checkpoint"]


class CheckpointError(SbiChurnError):
    """A checkpoint folder is missing or incomplete."""


def save_checkpoint(folder: str | Path, meta: dict, state: dict[str, Any]) -> None:
    """Write ``meta`` as ``config.json`` and ``state`` as ``model.pt``, each atomically."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    tmp = folder / "model.pt.tmp"
    torch.save(state, tmp)
    os.replace(tmp, folder / "model.pt")
    tmp = folder / "config.json.tmp"
    tmp.write_text(json.dumps(meta, indent=2, sort_keys=True))
    os.replace(tmp, folder / "config.json")


def load_checkpoint(folder: str | Path) -> tuple[dict, dict[str, Any]]:
    """``(meta, state)`` of a checkpoint folder; tensors only (``weights_only=True``)."""
    folder = Path(folder)
    if not (folder / "model.pt").is_file() or not (folder / "config.json").is_file():
        raise CheckpointError(
            f"{folder}: not a PPO checkpoint (needs model.pt and config.json); train one with "
            "`sbi-churn train-ppo --out FOLDER`"
        )
    meta = json.loads((folder / "config.json").read_text())
    state = torch.load(folder / "model.pt", map_location="cpu", weights_only=True)
    return meta, state


def build_agent(meta: dict) -> ActorCritic:
    """An untrained :class:`ActorCritic` of the checkpoint's shapes."""
    return ActorCritic(
        tuple(meta["image_shape"]),
        meta["vector_dim"],
        meta["n_actions"],
        hidden=meta["config"]["hidden"],
        obs_mode=meta["env"]["obs_mode"],
        # Checkpoints made before the spatial head existed have the dense one.
        policy_head=meta["config"].get("policy_head", "dense"),
    )


class PPOPolicy:
    """A trained policy for playing: ``act(obs, mask, rng) -> tap``.

    Sampling uses the Gumbel-max trick with the caller's numpy generator, so a play is
    reproducible from its seed whatever torch's global generator does.
    """

    def __init__(self, folder: str | Path, threads: int | None = 1) -> None:
        if threads:
            torch.set_num_threads(threads)
        self.meta, state = load_checkpoint(folder)
        self.agent = build_agent(self.meta)
        self.agent.load_state_dict(state["agent"])
        self.agent.eval()
        self.obs_mode = self.meta["env"]["obs_mode"]

    @torch.inference_mode()
    def logits(self, obs: dict, mask: np.ndarray) -> np.ndarray:
        """Masked logits ``(n_actions,)`` for one observation."""
        image = torch.as_tensor(np.asarray(obs["image"]))[None]
        vector = torch.as_tensor(np.asarray(obs["vector"], dtype=np.float32))[None]
        logits, _ = self.agent(image, vector)
        return masked_logits(logits, torch.as_tensor(mask)[None])[0].numpy()

    def act(
        self, obs: dict, mask: np.ndarray, rng: np.random.Generator, greedy: bool = False
    ) -> int:
        logits = self.logits(obs, mask)
        if greedy:
            return int(np.argmax(logits))
        return int(np.argmax(logits + rng.gumbel(size=logits.shape)))


def export_policy(src: str | Path, dst: str | Path) -> Path:
    """Copy a checkpoint's policy alone (no ICM, no optimizer state) to ``dst``: what playing
    needs, small enough to commit. Training cannot resume from it."""
    meta, state = load_checkpoint(src)
    keep = {k: state[k] for k in ("agent", "global_step", "update", "episodes")}
    save_checkpoint(dst, meta, keep)
    for name in ("curve.csv", "curve.png"):
        if (Path(src) / name).is_file():
            (Path(dst) / name).write_bytes((Path(src) / name).read_bytes())
    return Path(dst)
