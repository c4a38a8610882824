"""The game's optional dependencies, imported first so that a missing one names its extra.

``pip install sbi-churn`` gives the statistics core only; the game needs the ``game`` extra.
Without it, ``import sbi_churn.env`` (or any module under it) fails with one line,
:class:`~sbi_churn.tables.errors.MissingExtraError`, saying ``pip install 'sbi-churn[game]'``,
instead of a bare ``No module named 'pymunk'``.
"""

from __future__ import annotations

from sbi_churn.tables.errors import require

PURPOSE = "The blast puzzle game (sbi_churn.env)"
pymunk = require("pymunk", "game", PURPOSE)
gymnasium = require("gymnasium", "game", PURPOSE)
