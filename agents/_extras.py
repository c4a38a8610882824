"""The PPO modules' optional dependency, imported first so that a missing torch names its extra.

The MCTS variants with random rollouts, the reference policies and the runner need no torch;
PPO and the DRL rollouts do. Without torch, ``import sbi_churn.agents.ppo`` (or any module that
needs it) fails with one line, :class:`~sbi_churn.tables.errors.MissingExtraError`, saying
``pip install 'sbi-churn[agents]'``, instead of a bare ``No module named 'torch'``.
"""

from __future__ import annotations

from sbi_churn.tables.errors import require

torch = require("torch", "agents", "PPO and the DRL MCTS variants (sbi_churn.agents)")
