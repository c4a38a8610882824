"""sbi_churn: predict human pass and churn rates of puzzle-game levels from AI gameplay.

The data flows one way::

    game (sbi_churn.env) -> runs (sbi_churn.agents) -> features -> predictors -> reports

The statistics core (this package without ``env`` and ``agents``) reads tables, so a studio
with its own game and its own AI players uses it alone. Heavy optional parts (torch, pymunk,
ray) are imported only by the subpackages that need them.
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

from .tables import validate_features, validate_human, validate_runs
from .tables.errors import MissingExtraError, NotFittedError, SbiChurnError, TableError
from .tables.io import read_features, read_human, read_runs, read_table, write_table

try:
    __version__ = version("sbi-churn")
except PackageNotFoundError:  # pragma: no cover - running from a source tree without install
    __version__ = "0.0.0+unknown"

__all__ = [
    "MissingExtraError",
    "NotFittedError",
    "SbiChurnError",
    "TableError",
    "__version__",
    "read_features",
    "read_human",
    "read_runs",
    "read_table",
    "validate_features",
    "validate_human",
    "validate_runs",
    "write_table",
]
