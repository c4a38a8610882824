"""A damaged stored fit gets a one-line error, and a fit folder is never left half-written.

One tiny fit (module fixture) is copied per test and damaged: ``model.json`` truncated, empty,
of an unknown format or missing a key; ``posterior.nc`` truncated or changed after the fit;
``features.csv`` / ``human.csv`` that disagree with the posterior. Writers that die mid-write
(an exception, SIGKILL) leave the previous fit intact; a second writer is refused.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner
from tiny_fits import N_LEVELS, N_TELEMETRY, tiny_fit

from sbi_churn.cli import main
from sbi_churn.inference import arviz_compat as azc
from sbi_churn.inference.model_store import FORMAT_VERSION
from sbi_churn.tables.errors import SbiChurnError


@pytest.fixture(scope="module")
def stored(tmp_path_factory):
    """A tiny fit by ``sbi-churn fit``: (inputs folder, fit folder). Never modified."""
    root = tmp_path_factory.mktemp("stored_fit")
    tiny_fit(root, chains=1, draws=20, grid=(4, 6))
    return root, root / "fit"


@pytest.fixture
def fit_copy(stored, tmp_path):
    """A copy of the stored fit to damage, and the inputs folder."""
    root, fit = stored
    return root, Path(shutil.copytree(fit, tmp_path / "fit"))


def digests(folder: Path) -> dict[str, str]:
    """sha256 of every file under ``folder`` by relative path."""
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def one_line_error(result) -> str:
    """The CLI failed with exit code 1 and printed exactly one line, ``Error: ...``."""
    assert result.exit_code == 1, result.output
    lines = result.output.splitlines()
    assert len(lines) == 1, result.output
    assert lines[0].startswith("Error: "), result.output
    assert "Traceback" not in result.output
    return lines[0]


def predict_error(root: Path, fit: Path, tmp_path: Path) -> str:
    """``sbi-churn predict`` on ``fit``: its one error line; it wrote nothing, lost nothing."""
    out = tmp_path / "pred"
    out.mkdir()
    (out / "earlier.csv").write_text("level,pass_rate\n1,0.5\n")
    before = digests(fit), digests(out)
    args = ["predict", "--posterior", str(fit), "--features", str(root / "features.csv")]
    line = one_line_error(CliRunner().invoke(main, [*args, "--out", str(out)]))
    assert (digests(fit), digests(out)) == before
    assert "refit" in line
    return line


def siblings(folder: Path) -> list[str]:
    """Hidden names the store keeps beside ``folder`` (temporary, moved-aside, lock)."""
    return sorted(p.name for p in folder.parent.iterdir() if p.name.startswith(f".{folder.name}."))


# --- damaged model.json ---------------------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "problem"),
    [
        ('{"model": [1,2', "is not valid JSON"),
        ("", "is empty"),
        ("[1, 2]", "holds a JSON list, not an object"),
    ],
)
def test_predict_names_a_model_json_that_is_not_json(fit_copy, tmp_path, text, problem):
    root, fit = fit_copy
    (fit / "model.json").write_text(text)
    line = predict_error(root, fit, tmp_path)
    assert f"{fit / 'model.json'}: {problem}" in line


def test_predict_names_an_unknown_format(fit_copy, tmp_path):
    root, fit = fit_copy
    meta = json.loads((fit / "model.json").read_text())
    (fit / "model.json").write_text(json.dumps({**meta, "format": 99}))
    line = predict_error(root, fit, tmp_path)
    assert "model.json: format 99 is not one this sbi-churn reads (4)" in line


@pytest.mark.parametrize("key", ["format", "class", "params", "posterior_sha256"])
def test_predict_names_a_missing_key(fit_copy, tmp_path, key):
    root, fit = fit_copy
    meta = json.loads((fit / "model.json").read_text())
    del meta[key]
    (fit / "model.json").write_text(json.dumps(meta))
    assert f"model.json: has no '{key}' key" in predict_error(root, fit, tmp_path)


@pytest.mark.parametrize("version", [1, 2, 3])
def test_a_fit_of_the_earlier_model_is_refused_with_a_line_that_says_refit(
    fit_copy, tmp_path, version
):
    root, fit = fit_copy
    meta = json.loads((fit / "model.json").read_text())
    (fit / "model.json").write_text(json.dumps({**meta, "format": version}))
    line = predict_error(root, fit, tmp_path)
    assert f"model.json: format {version} holds a fit of an earlier population model" in line
    assert "refit with this version" in line


# --- damaged posterior.nc -------------------------------------------------------------------


def truncate(path: Path, size: int = 5000) -> None:
    path.write_bytes(path.read_bytes()[:size])


def test_predict_names_a_truncated_posterior_by_its_checksum(fit_copy, tmp_path):
    root, fit = fit_copy
    truncate(fit / "posterior.nc")
    line = predict_error(root, fit, tmp_path)
    assert f"{fit / 'posterior.nc'}: does not match model.json" in line


def test_predict_names_an_unreadable_posterior(fit_copy, tmp_path):
    root, fit = fit_copy
    truncate(fit / "posterior.nc")
    # The checksum agreeing, the file itself is read and found damaged.
    meta = json.loads((fit / "model.json").read_text())
    meta["posterior_sha256"] = hashlib.sha256((fit / "posterior.nc").read_bytes()).hexdigest()
    (fit / "model.json").write_text(json.dumps(meta))
    line = predict_error(root, fit, tmp_path)
    assert f"{fit / 'posterior.nc'}: could not be read as netCDF" in line


def test_a_posterior_changed_after_the_fit_is_refused(fit_copy, tmp_path):
    """Still valid netCDF, but not the draws stored with the fit: the checksum says so."""
    root, fit = fit_copy
    obj = azc.load(fit / "posterior.nc")
    # Rebuilt from its groups: a group of an ArviZ 1.x DataTree is a copy, not a view.
    parts = {name: azc.group(obj, name) for name in azc.groups(obj)}
    post = parts["posterior"] = parts["posterior"].assign(
        difficulty_coef=parts["posterior"]["difficulty_coef"] + 1.0
    )
    (fit / "posterior.nc").unlink()
    azc.save(azc._assemble(parts), fit / "posterior.nc")
    stored_coef = azc.group(azc.load(fit / "posterior.nc"), "posterior")["difficulty_coef"]
    assert np.allclose(stored_coef, post["difficulty_coef"])  # readable, and changed
    assert "posterior.nc: does not match model.json" in predict_error(root, fit, tmp_path)


# --- tables that disagree with the posterior ------------------------------------------------


@pytest.mark.parametrize(
    ("name", "change", "expected"),
    [
        (
            "features.csv",
            lambda t: t.iloc[:-1],
            [f"has {N_LEVELS - 1} levels but the posterior", f"has {N_LEVELS}"],
        ),
        (
            "features.csv",
            lambda t: t.rename(columns={t.columns[1]: "renamed"}),
            ["its feature columns", "'renamed'", "feature_names"],
        ),
        (
            "human.csv",
            lambda t: t.iloc[:-1],
            [f"has telemetry of levels 1-{N_TELEMETRY - 1}", f"fitted on levels 1-{N_TELEMETRY}"],
        ),
    ],
    ids=["features_of_other_levels", "features_of_other_columns", "human_of_other_levels"],
)
def test_predict_names_a_stored_table_that_disagrees_with_the_posterior(
    fit_copy, tmp_path, name, change, expected
):
    root, fit = fit_copy
    change(pd.read_csv(fit / name)).to_csv(fit / name, index=False)
    line = predict_error(root, fit, tmp_path)
    assert f"{fit / name}: {expected[0]}" in line
    assert all(text in line for text in expected[1:])


def test_the_python_api_raises_the_same_one_line_error(fit_copy):
    from sbi_churn.inference.model_store import load_model

    _, fit = fit_copy
    (fit / "model.json").write_text('{"model": [1,2')
    with pytest.raises(SbiChurnError, match=r"model\.json: is not valid JSON") as caught:
        load_model(fit)
    assert "\n" not in str(caught.value)


# --- writers: atomic folder, lock -----------------------------------------------------------


@pytest.fixture
def quick_fit(stored, monkeypatch):
    """``sbi-churn fit`` args into ``out`` with NUTS replaced by the stored fit (no sampling):
    every write step of the command still runs."""
    from sbi_churn.inference.model_store import load_model
    from sbi_churn.predictors import bayesian

    root, fit = stored
    loaded = load_model(fit)
    monkeypatch.setattr(loaded, "fit", lambda features, human: loaded)

    def stored_fit(**settings):  # the predictor class, however it is built: the stored fit
        return loaded

    stored_fit.from_settings = lambda sampler, grid=None, **params: loaded
    monkeypatch.setattr(bayesian, "BayesianPopulationPredictor", stored_fit)

    def args(out: Path) -> list[str]:
        inputs = ["--features", str(root / "features.csv"), "--human", str(root / "human.csv")]
        return ["fit", *inputs, "--out", str(out), "--chains", "1", "--draws", "20"]

    return args


def test_a_refit_replaces_the_folder_and_keeps_other_files(fit_copy, quick_fit):
    _, fit = fit_copy
    (fit / "notes.txt").write_text("mine\n")
    (fit / "pred").mkdir()
    (fit / "pred" / "predictions.csv").write_text("level\n1\n")
    (fit / "ppc_levels.png").write_bytes(b"stale plot of an older run")
    old_hash = json.loads((fit / "model.json").read_text())["posterior_sha256"]
    (fit / "posterior.nc").unlink()  # replaced by the refit, whatever state it was in
    result = CliRunner().invoke(main, quick_fit(fit))
    assert result.exit_code == 0, result.output
    assert (fit / "notes.txt").read_text() == "mine\n"
    assert (fit / "pred" / "predictions.csv").read_text() == "level\n1\n"
    assert (fit / "ppc_levels.png").read_bytes() != b"stale plot of an older run"
    meta = json.loads((fit / "model.json").read_text())
    assert meta["format"] == FORMAT_VERSION and meta["posterior_sha256"] != ""
    assert (
        meta["posterior_sha256"] == hashlib.sha256((fit / "posterior.nc").read_bytes()).hexdigest()
    )
    assert old_hash  # the old folder was a format-2 fit too
    assert siblings(fit) == []


def test_a_fit_that_dies_mid_write_leaves_the_previous_fit(fit_copy, quick_fit, monkeypatch):
    from sbi_churn.cli import fit as fit_command
    from sbi_churn.inference.model_store import load_model

    _, fit = fit_copy
    before = digests(fit)

    def crash(*args, **kwargs):
        raise RuntimeError("killed while writing plots")

    # After the stored model, predictions and diagnostics are written: a half folder.
    monkeypatch.setattr(fit_command, "write_plots", crash)
    result = CliRunner().invoke(main, quick_fit(fit))
    assert isinstance(result.exception, RuntimeError)
    assert digests(fit) == before
    assert siblings(fit) == []
    load_model(fit)


def test_a_first_fit_that_dies_leaves_no_folder(tmp_path, quick_fit, monkeypatch):
    from sbi_churn.cli import fit as fit_command

    monkeypatch.setattr(fit_command, "write_plots", lambda *a, **k: 1 / 0)
    result = CliRunner().invoke(main, quick_fit(tmp_path / "new"))
    assert isinstance(result.exception, ZeroDivisionError)
    assert sorted(p.name for p in tmp_path.iterdir()) == []


HOLD = """
import os, signal, sys, time
from pathlib import Path
from sbi_churn.inference.model_store import MODEL_FILES
from sbi_churn.tables.output_folder import atomic_folder

with atomic_folder(sys.argv[1], owned=MODEL_FILES) as work:
    (work / "model.json").write_text('{"format": 2, "half')
    print("writing", flush=True)
    if sys.argv[2] == "kill":
        os.kill(os.getpid(), signal.SIGKILL)
    time.sleep(120)
"""


def start_writer(out: Path, mode: str) -> subprocess.Popen:
    """A process writing ``out`` through the store; returns once it holds the lock."""
    proc = subprocess.Popen(
        [sys.executable, "-c", textwrap.dedent(HOLD), str(out), mode],
        stdout=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout.readline().strip() == "writing"
    return proc


def test_a_writer_killed_by_sigkill_leaves_the_previous_fit(fit_copy, quick_fit):
    from sbi_churn.inference.model_store import load_model

    _, fit = fit_copy
    before = digests(fit)
    proc = start_writer(fit, "kill")
    assert proc.wait(timeout=60) == -signal.SIGKILL
    assert digests(fit) == before  # the half-written model.json is not under the out name
    assert [name for name in siblings(fit) if ".tmp-" in name]  # it is in a hidden sibling
    load_model(fit)
    # The kernel dropped the dead writer's lock: the next writer runs, and tidies up.
    result = CliRunner().invoke(main, quick_fit(fit))
    assert result.exit_code == 0, result.output
    assert siblings(fit) == []
    load_model(fit)


def test_a_second_concurrent_writer_is_refused_in_one_line(fit_copy, quick_fit):
    _, fit = fit_copy
    before = digests(fit)
    proc = start_writer(fit, "hold")
    try:
        line = one_line_error(CliRunner().invoke(main, quick_fit(fit)))
        assert f"{fit}: another sbi-churn process (pid {proc.pid}) is writing this folder" in line
        assert digests(fit) == before
    finally:
        proc.kill()
        proc.wait(timeout=60)


def test_a_writer_killed_between_its_two_renames_gets_the_old_fit_back(fit_copy, quick_fit):
    """The one moment ``out`` is missing: the next writer puts the moved-aside fit back first,
    so even when it fails, the previous fit is in place."""
    from sbi_churn.inference.model_store import load_model

    _, fit = fit_copy
    before = digests(fit)
    os.rename(fit, fit.parent / f".{fit.name}.old-1-dead")
    args = quick_fit(fit)
    args[args.index("--features") + 1] = str(fit.parent / "no-such-features.csv")
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 1 and "no-such-features.csv" in result.output
    assert digests(fit) == before and siblings(fit) == []
    load_model(fit)


def test_fit_refuses_to_replace_a_folder_that_holds_no_fit(tmp_path, quick_fit):
    (tmp_path / "data").mkdir()
    (tmp_path / "data" / "runs.csv").write_text("level\n1\n")
    before = digests(tmp_path)
    line = one_line_error(CliRunner().invoke(main, quick_fit(tmp_path / "data")))
    assert "is not empty and holds no stored fit (no model.json)" in line
    assert digests(tmp_path) == before
