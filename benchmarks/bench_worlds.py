"""Benchmark: the Bayesian population model's future-levels forecast, judged on several worlds.

Each world is a level sequence with telemetry, fitted on its first levels and forecast on the
rest (the "future levels" split of the evaluation protocol), exactly as ``sbi-churn forecast``
does it (F3P features, difficulty trend in the level's position, 90 % intervals):

* ``bundled``: the bundled virtual-human benchmark, fitted on levels 1-134, 135-168 forecast;
  features F3P of ``mcts-drl-myopic`` with PPO's best-run features, as the CLI's default;
* ``model``: Features and Human tables simulated from the Bayesian model itself
  (``simulate_dataset``, ``--levels`` levels, ``--players`` players, ``--data-seed``), fitted
  on the first 134/168 of the levels: the model judged where it is right;
* ``misspecified-<seed>`` for each ``--world-seeds``: ``WorldSettings.draw(seed,
  n_levels=--levels, n_players=--players)`` simulated with ``simulate_world(settings, seed)``,
  F3P of ``mcts-drl-myopic`` with PPO's best-run features, fitted on ``world.n_released``
  levels: a studio whose players the model was not written for.

Per world it records every held-out level's truth and the Bayesian prediction with its 90 %
and 50 % intervals (and the comparison predictors' points); the MSE of pass and churn of the
Bayesian posterior mean beside the paper's baseline and extended predictors; the coverage of
both intervals with its binomial standard error ``sqrt(c (1 - c) / n)``; and the fit's
diagnostics over the global sites (``GLOBAL_SITES``, through ``inference.diagnostics.diagnose``):
max R-hat, min bulk and tail ESS, divergences, stuck chains, fit wall time and min bulk ESS per
fit second (warm-up included). Then the coverage and MSE pooled over every held-out level of
every world, and per world whether the targets hold:

* sampler: R-hat <= 1.01, bulk and tail ESS >= 400 for every global, 0 divergences;
* intervals: 90 % coverage in 85-95 %, 50 % coverage in 40-60 % (pass and churn);
* points: Bayesian churn MSE <= the extended predictor's, pass MSE <= the baseline's.

Resumable: each world's result is a JSON file under ``--out`` named by the world and a key of
every setting that changes it, the code of the model included (a hash of
``sbi_churn/{population,predictors,worlds,features}/*.py`` and ``studies/forecast.py``), so a
changed model is never served a stale result; an existing file with the same key is reused
(``--fresh`` refits). The summary (per-world and pooled tables, the command line) goes to
``benchmarks/results/bench_worlds.txt`` and is rewritten after every world. Timings are
wall-clock on a shared machine; CPU seconds and the load average are recorded beside them.

    python benchmarks/bench_worlds.py                      # all worlds, CLI defaults
    python benchmarks/bench_worlds.py --compare baseline   # skip the slower extended predictor
    python benchmarks/bench_worlds.py --worlds model,misspecified --world-seeds 0 1 2 3 4
    python benchmarks/bench_worlds.py --quick              # tiny, to check it runs (~2 min)
    python benchmarks/bench_worlds.py --compare baseline --summary-only   # tables, no fits

Why one script of some 470 lines: its steps (settings and result keys, building a world,
fitting and scoring it, resuming) are one pipeline, each step used once; the figures, targets
and tables are ``worlds_summary.py``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import resource
import sys
import tempfile
import time
import traceback
from pathlib import Path
from typing import Any

from worlds_summary import (
    AGENT,
    CODE,
    FEATURE_SET,
    INTERVALS,
    RATES,
    coverage_of,
    git,
    summary_lines,
    world_line,
)

from sbi_churn.predictors.settings import FORECAST_SAMPLER

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
DEFAULT_OUT = RESULTS / "bench_worlds"
SUMMARY = RESULTS / "bench_worlds.txt"
BUNDLED_FIT, BUNDLED_LEVELS = 134, 168
FORMAT = 1  # of the result files


# ---- settings, keys, files -------------------------------------------------------------------


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--worlds",
        default="bundled,model,misspecified",
        help="comma-separated: bundled, model, misspecified (one per --world-seeds) or "
        "misspecified-<seed>",
    )
    parser.add_argument("--world-seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument(
        "--levels", type=int, default=168, help="levels of the model and misspecified worlds"
    )
    parser.add_argument(
        "--players", type=int, default=100_000, help="players of the model and misspecified worlds"
    )
    parser.add_argument("--data-seed", type=int, default=0, help="seed of the model world's data")
    parser.add_argument("--chains", type=int, default=4)
    parser.add_argument("--warmup", type=int, default=FORECAST_SAMPLER.warmup)
    parser.add_argument("--draws", type=int, default=FORECAST_SAMPLER.draws)
    parser.add_argument("--seed", type=int, default=0, help="sampler seed")
    parser.add_argument("--target-accept", type=float, default=0.85)
    parser.add_argument(
        "--compare",
        default="baseline,extended",
        help="the paper's predictors beside the Bayesian one, comma-separated ('none': none)",
    )
    parser.add_argument("--out", default=None, help=f"result files (default {DEFAULT_OUT})")
    parser.add_argument("--summary", default=None, help=f"summary file (default {SUMMARY})")
    parser.add_argument("--fresh", action="store_true", help="refit even where a result exists")
    parser.add_argument(
        "--summary-only",
        action="store_true",
        help="fit nothing: rebuild the summary from the newest result file of each world under "
        "--out whose settings match, whatever code hash it was measured with (named there)",
    )
    parser.add_argument(
        "--quick",
        action="store_true",
        help="tiny: 1 chain x (30 + 30), 40 levels, 5000 players, worlds model and "
        "misspecified-0, baseline only; results under the temporary folder",
    )
    args = parser.parse_args(argv)
    if args.quick:
        args.chains, args.warmup, args.draws = 1, 30, 30
        args.levels, args.players = 40, 5_000
        args.worlds, args.world_seeds, args.compare = "model,misspecified", [0], "baseline"
        quick = Path(tempfile.gettempdir()) / "bench_worlds_quick"
        args.out = args.out or str(quick)
        args.summary = args.summary or str(quick / "bench_worlds.txt")
    args.out = Path(args.out or DEFAULT_OUT)
    args.summary = Path(args.summary or SUMMARY)
    args.compare = [n.strip() for n in args.compare.split(",") if n.strip() not in ("", "none")]
    unknown = [n for n in args.compare if n not in ("baseline", "extended")]
    if unknown:
        parser.error(f"--compare: unknown predictor {unknown[0]!r} (baseline, extended, none)")
    args.world_names = world_names(args.worlds, args.world_seeds, parser)
    return args


def world_names(spec: str, seeds: list[int], parser: argparse.ArgumentParser) -> list[str]:
    names: list[str] = []
    for part in (p.strip() for p in spec.split(",")):
        if part in ("bundled", "model"):
            names.append(part)
        elif part == "misspecified":
            names += [f"misspecified-{s}" for s in seeds]
        elif part.startswith("misspecified-") and part.split("-", 1)[1].isdigit():
            names.append(part)
        elif part:
            parser.error(f"--worlds: unknown world {part!r} (bundled, model, misspecified)")
    return list(dict.fromkeys(names))


def code_hash() -> str:
    """sha256 over the contents of the model's code (:data:`CODE`), path by path."""
    digest = hashlib.sha256()
    for pattern in CODE:
        for path in sorted(ROOT.glob(pattern)):
            digest.update(str(path.relative_to(ROOT)).encode() + b"\0")
            digest.update(path.read_bytes() + b"\0")
    return digest.hexdigest()[:12]


def world_settings(name: str, args: argparse.Namespace, code: str) -> dict[str, Any]:
    """Every setting that changes this world's result (its file's key is their hash)."""
    settings: dict[str, Any] = {
        "format": FORMAT,
        "world": name,
        "code": code,
        "chains": args.chains,
        "warmup": args.warmup,
        "draws": args.draws,
        "seed": args.seed,
        "target_accept": args.target_accept,
        "position_trend": True,
        "compare": list(args.compare),
        "intervals": list(INTERVALS),
    }
    if name != "bundled":
        settings.update(levels=args.levels, players=args.players)
    if name == "model":
        settings["data_seed"] = args.data_seed
    return settings


def result_path(out: Path, settings: dict[str, Any]) -> Path:
    key = hashlib.sha256(json.dumps(settings, sort_keys=True).encode()).hexdigest()[:10]
    return out / f"{settings['world']}_{key}.json"


def latest_result(out: Path, settings: dict[str, Any]) -> dict[str, Any] | None:
    """The newest result file under ``out`` with these settings, the code hash aside."""
    want = {k: v for k, v in settings.items() if k != "code"}
    found = []
    for path in out.glob(f"{settings['world']}_*.json"):
        record = json.loads(path.read_text())
        if {k: v for k, v in record["settings"].items() if k != "code"} == want:
            found.append((record["written"], path.stat().st_mtime, record))
    return max(found, key=lambda f: f[:2])[2] if found else None


def _plain(value: Any) -> Any:
    """JSON-ready: numpy scalars to Python, NaN to None, containers recursively."""
    import numpy as np

    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, (np.bool_, bool)):
        return bool(value)
    if isinstance(value, (np.integer, int)):
        return int(value)
    if isinstance(value, (np.floating, float)):
        return None if not math.isfinite(float(value)) else float(value)
    return value


def write_json(path: Path, data: dict[str, Any]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(_plain(data), indent=1) + "\n")
    os.replace(tmp, path)


# ---- the worlds -------------------------------------------------------------------------------


def build_world(name: str, args: argparse.Namespace):
    """``(features, human, last_fit_level, info)`` of one world."""
    import pandas as pd

    from sbi_churn.features import compute_features

    if name == "bundled":
        from sbi_churn.tables.io import read_human, read_runs
        from sbi_churn.virtual_humans import BUNDLED_DIR

        runs = pd.concat(
            [read_runs(BUNDLED_DIR / f"runs_{a}.parquet") for a in (AGENT, "ppo")],
            ignore_index=True,
        )
        human = read_human(BUNDLED_DIR / "human.csv")
        features = compute_features(runs, AGENT, FEATURE_SET, n_levels=int(runs["level"].max()))
        info = {"source": "bundled virtual-human benchmark", "features": f"{FEATURE_SET} {AGENT}"}
        return features, human, BUNDLED_FIT, info
    if name == "model":
        from sbi_churn.population.bayes_model import simulate_dataset

        features, human, _ = simulate_dataset(
            args.levels, 3, players=args.players, seed=args.data_seed
        )
        cut = max(1, min(args.levels - 1, round(BUNDLED_FIT / BUNDLED_LEVELS * args.levels)))
        info = {"source": f"simulate_dataset(seed={args.data_seed})", "features": "x1-x3"}
        return features, human, cut, info
    from sbi_churn.worlds.misspecified import WorldSettings, simulate_world

    seed = int(name.split("-", 1)[1])
    settings = WorldSettings.draw(seed, n_levels=args.levels, n_players=args.players)
    world = simulate_world(settings, seed)
    features = compute_features(world.runs, AGENT, FEATURE_SET, n_levels=world.n_levels)
    info = {
        "source": f"WorldSettings.draw({seed}), simulate_world(seed={seed})",
        "features": f"{FEATURE_SET} {AGENT}",
        "world_settings": settings.to_dict(),
        "world_levels": world.n_levels,
        "last_level_players": int(world.human["players"].iloc[-1]),
    }
    return features, world.human, world.n_released, info


def _cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def run_world(name: str, args: argparse.Namespace) -> dict[str, Any]:
    """Fit one world, forecast its held-out levels, score and diagnose; the result dict."""
    import numpy as np

    from sbi_churn.inference.diagnostics import diagnose
    from sbi_churn.inference.model_store import predictor_to_arviz
    from sbi_churn.population.bayes_model import GLOBAL_SITES
    from sbi_churn.predictors.baseline import BaselinePredictor
    from sbi_churn.predictors.bayesian import BayesianPopulationPredictor
    from sbi_churn.predictors.extended import ExtendedPredictor
    from sbi_churn.studies.forecast import forecast_new_levels

    start = time.perf_counter()
    features, human, cut, info = build_world(name, args)
    build_s = time.perf_counter() - start
    bayesian = BayesianPopulationPredictor(
        num_chains=args.chains,
        num_warmup=args.warmup,
        num_samples=args.draws,
        target_accept=args.target_accept,
        position_trend=True,
        seed=args.seed,
    )
    clock: dict[str, float] = {}
    fit = bayesian.fit

    def timed_fit(*a, **kw):  # the fit alone: forecast_new_levels's fit_s includes predict
        t, cpu = time.perf_counter(), _cpu()
        out = fit(*a, **kw)
        clock.update(wall=time.perf_counter() - t, cpu=_cpu() - cpu)
        return out

    bayesian.fit = timed_fit
    known = {"baseline": BaselinePredictor, "extended": ExtendedPredictor}
    load_before = os.getloadavg()
    result = forecast_new_levels(
        features,
        human,
        last_fit_level=cut,
        interval=INTERVALS[0],
        bayesian=bayesian,
        compare={n: known[n]() for n in args.compare},
    )
    predicted = {INTERVALS[0]: result.predictions, INTERVALS[1]: None}
    predicted[INTERVALS[1]] = result.bayesian.predict(features, interval=INTERVALS[1])
    points = {n: p.predict(features) for n, p in result.others.items()}
    held = result.predictions.index[result.predictions["role"] == "held back"]

    levels = []
    for level in held:
        row: dict[str, Any] = {"level": int(level)}
        for short, rate in RATES.items():
            row[f"{short}_human"] = result.predictions.loc[level, f"{rate}_human"]
            row[f"{short}_bayesian"] = result.predictions.loc[level, rate]
            for p, table in predicted.items():
                tag = f"{round(p * 100)}"
                row[f"{short}_lo{tag}"] = table.loc[level, f"{rate}_lo"]
                row[f"{short}_hi{tag}"] = table.loc[level, f"{rate}_hi"]
            for other, table in points.items():
                row[f"{short}_{other}"] = table.loc[level, rate]
        levels.append(row)

    posterior = predictor_to_arviz(result.bayesian)
    report = diagnose(posterior, var_names=list(GLOBAL_SITES), loo=False)
    params = report.parameters
    steps = np.asarray(result.bayesian.sample_stats_["num_steps"])
    rhat = params["r_hat"].max()
    bulk, tail = params["ess_bulk"].min(), params["ess_tail"].min()
    diagnostics = {
        "max_rhat": rhat,
        "max_rhat_site": str(params["r_hat"].idxmax()) if params["r_hat"].notna().any() else None,
        "min_bulk_ess": bulk,
        "min_bulk_ess_site": str(params["ess_bulk"].idxmin())
        if params["ess_bulk"].notna().any()
        else None,
        "min_tail_ess": tail,
        "divergences": None if report.divergences is None else int(np.sum(report.divergences)),
        "stuck_chains": list(report.stuck_chains),
        "rerun_chains": list(getattr(result.bayesian, "rerun_chains_", [])),
        "mean_leapfrog_steps": float(steps.mean()),
        "fit_wall_s": clock["wall"],
        "fit_cpu_s": clock["cpu"],
        "min_bulk_ess_per_s": bulk / clock["wall"],
        "warnings": list(report.warnings),
    }
    scores = {
        name_: {"pass_mse": row["pass_mse"], "churn_mse": row["churn_mse"], "fit_s": row["fit_s"]}
        for name_, row in result.scores.iterrows()
    }
    return {
        "world": name,
        "info": info,
        "n_levels": len(features),
        "last_fit_level": int(cut),
        "held_out": len(held),
        "held_levels": [int(held.min()), int(held.max())],
        "coefficients": list(result.bayesian.coefficient_names_),
        "levels": levels,
        "scores": scores,
        "coverage": coverage_of(levels),
        "diagnostics": diagnostics,
        "world_build_s": build_s,
        "total_s": time.perf_counter() - start,
        "load_average": [*load_before, *os.getloadavg()],
    }


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    from tqdm.auto import tqdm

    code = code_hash()
    if args.summary_only:
        return summary_only(args, code)
    print(
        f"bench_worlds: {', '.join(args.world_names)}; {args.chains} chains x "
        f"({args.warmup} + {args.draws}); compare {', '.join(args.compare) or 'none'}; "
        f"results in {args.out}; code {code}",
        flush=True,
    )
    results: dict[str, dict[str, Any]] = {}
    failed: list[str] = []
    bar = tqdm(args.world_names, desc="worlds", unit="world", disable=None)
    for name in bar:
        bar.set_postfix_str(name)
        settings = world_settings(name, args, code)
        path = result_path(args.out, settings)
        if path.is_file() and not args.fresh:
            results[name] = json.loads(path.read_text())["result"]
            tqdm.write(f"{world_line(results[name])} [reused {path.name}]")
        else:
            try:
                result = run_world(name, args)
            except Exception:  # one world's failure must not lose the others
                failed.append(name)
                tqdm.write(f"{name}: FAILED\n{traceback.format_exc()}")
                continue
            record = {
                "settings": settings,
                "git_head": git("rev-parse", "--short", "HEAD"),
                "written": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
                "result": result,
            }
            write_json(path, record)
            results[name] = json.loads(path.read_text())["result"]  # as a reader will see it
            tqdm.write(f"{world_line(results[name])} [{result['total_s']:.0f} s, {path.name}]")
        pending = [n for n in args.world_names if n not in results]
        lines = summary_lines(list(results.values()), args, code, pending)
        args.summary.parent.mkdir(parents=True, exist_ok=True)
        args.summary.write_text("\n".join(lines) + "\n")
    bar.close()
    print("\n" + "\n".join(summary_lines(list(results.values()), args, code, failed)))
    print(f"\nWrote {args.summary} and {len(results)} result file(s) in {args.out}")
    return 1 if failed else 0


def summary_only(args: argparse.Namespace, code: str) -> int:
    results, missing, codes = [], [], set()
    for name in args.world_names:
        record = latest_result(args.out, world_settings(name, args, code))
        if record is None:
            missing.append(name)
            continue
        results.append(record["result"])
        codes.add(record["settings"]["code"])
    measured = ", ".join(sorted(codes)) or "none"
    lines = summary_lines(results, args, f"{measured} (measured; the tree's now {code})", missing)
    args.summary.parent.mkdir(parents=True, exist_ok=True)
    args.summary.write_text("\n".join(lines) + "\n")
    print("\n".join(lines) + f"\n\nWrote {args.summary} from {len(results)} result file(s)")
    return 1 if missing else 0


if __name__ == "__main__":
    sys.exit(main())
