"""The statistics core stays light: importing it loads no game, agent or cluster library."""

from __future__ import annotations

import pkgutil
import subprocess
import sys

import sbi_churn

HEAVY = ("torch", "pymunk", "gymnasium", "ray", "pygame")
# Subpackages that are allowed to need the optional extras.
OPTIONAL = (
    "sbi_churn.env",
    "sbi_churn.agents",
    "sbi_churn.cli",
)


def _core_modules() -> list[str]:
    names = [m.name for m in pkgutil.walk_packages(sbi_churn.__path__, "sbi_churn.")]
    return sorted(n for n in names if not n.startswith(OPTIONAL))


def _loaded_after(code: str, tmp_path) -> list[str]:
    probe = f"import sys\n{code}\nprint(','.join(m for m in {HEAVY!r} if m in sys.modules))"
    # Run outside the source tree so the installed package is what gets imported.
    out = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, cwd=tmp_path, check=True
    )
    return [m for m in out.stdout.strip().split(",") if m]


def test_import_sbi_churn_loads_no_heavy_library(tmp_path):
    assert _loaded_after("import sbi_churn", tmp_path) == []


def test_statistics_core_modules_load_no_heavy_library(tmp_path):
    modules = _core_modules()
    assert "sbi_churn.tables" in modules
    code = "\n".join(f"import {name}" for name in modules)
    assert _loaded_after(code, tmp_path) == []


def test_cli_help_loads_no_heavy_library(tmp_path):
    code = (
        "from click.testing import CliRunner\nfrom sbi_churn.cli import main\n"
        "r = CliRunner().invoke(main, ['--help'])\nassert r.exit_code == 0, r.output"
    )
    assert _loaded_after(code, tmp_path) == []


def test_no_bare_env_or_agents_package_is_installed(tmp_path):
    code = (
        "import importlib.util as u\n"
        "assert u.find_spec('env') is None, 'a bare env package is importable'\n"
        "assert u.find_spec('agents') is None, 'a bare agents package is importable'"
    )
    subprocess.run([sys.executable, "-c", code], cwd=tmp_path, check=True)
