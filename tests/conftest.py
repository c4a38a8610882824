"""Fixtures shared by test files that run scripts or commands which fit the Bayesian model."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

try:
    from hypothesis import settings as _hypothesis_settings
except ImportError:  # the statistics-only stack may lack hypothesis
    _hypothesis_settings = None

# The toy game (toy_game.py) is importable by name here, in spawned worker processes (they
# inherit sys.path) and in subprocesses and Ray workers (they inherit PYTHONPATH).
_TESTS = str(Path(__file__).resolve().parent)
sys.path.insert(0, _TESTS)
os.environ["PYTHONPATH"] = os.pathsep.join(filter(None, [_TESTS, os.environ.get("PYTHONPATH")]))

if _hypothesis_settings is not None:
    # Property tests draw the same examples on every run: CI fails for a change, not a draw.
    _hypothesis_settings.register_profile("sbi_churn", derandomize=True)
    _hypothesis_settings.load_profile("sbi_churn")

#: XLA's cheapest compilation: the model compiles faster and runs slower, which a fit of a
#: few dozen draws does not notice.
FAST_COMPILE = "--xla_backend_optimization_level=0 --xla_llvm_disable_expensive_passes=true"


@pytest.fixture(scope="session")
def quick_jax_env(request, tmp_path_factory) -> dict[str, str]:
    """Environment for a subprocess that fits the model on quick settings.

    With a few dozen NUTS draws, compiling the model is most of a fit's time. Subprocesses
    share one persistent JAX compilation cache, kept in pytest's cache folder between sessions
    (``.pytest_cache/d/jax_compilation_cache``, a few MB; ``pytest --cache-clear`` empties it),
    so a script that fits data already fitted, in this session or an earlier one, skips the
    compile; and XLA compiles with its fastest settings.
    """
    cache = getattr(request.config, "cache", None)  # None under ``-p no:cacheprovider``
    folder = (
        cache.mkdir("jax_compilation_cache")
        if cache is not None
        else tmp_path_factory.mktemp("jax_compilation_cache")
    )
    return {
        **os.environ,
        "MPLBACKEND": "Agg",
        "JAX_COMPILATION_CACHE_DIR": str(folder),
        "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0",
        "XLA_FLAGS": f"{os.environ.get('XLA_FLAGS', '')} {FAST_COMPILE}".strip(),
    }
