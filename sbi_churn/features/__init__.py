"""Features: per-level features from Runs tables, and the best-run correlation study."""

from . import compute
from .compute import *  # noqa: F403 (the package's names are compute's)

__all__ = list(compute.__all__)
