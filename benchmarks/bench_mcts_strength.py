"""Playing strength of an MCTS planner against recorded runs of an earlier one (issue 26).

Plays runs of ``--agent`` (default DRL-Myopic MCTS at the paper's budget: 200 iterations, 10
rollout moves) on ``--levels`` or the ``--hardest`` N levels of the ladder (lowest pass rate of
the bundled virtual-human benchmark), ``--runs`` runs each, and compares them with a reference
Runs table of the same agent played by an earlier planner: each run's seed depends only on
``(level, agent, run)``, so a planner that decides alike reproduces the reference rows exactly.
Printed: how many replayed runs equal their reference row (passed, moves used, goals cleared,
reward to the bit), and per level and overall the pass rate and goals-cleared share of both,
with the reference's binomial standard error; the check is that the new planner's figures lie
within two standard errors of the reference's.

A reference row can also differ because other code (the game, its kernels) changed after it
was played. ``--attribute REV`` replays each run that differs with the planner of git revision
``REV`` (its policy head, ``agents/networks.py``, and its tap weights; the rest is today's
code): where that run equals the new planner's, the difference does not come from the policy
head.

Resumable: the runs are stored as a playtest's under ``--out`` (one run a chunk, saved as it
ends), played in rounds (the first run of every level, then the next, ...), so a partial study
covers all levels alike; rerun the command to go on. Pin it to one core on a shared machine.

    python benchmarks/bench_mcts_strength.py --checkpoint agents/checkpoints/ppo_ladder \\
        --reference benchmarks/results/table2_200_iterations_20_runs/runs_mcts-drl-myopic.csv \\
        --levels 48,60,116,144,156 --runs 10-19 --attribute 873dc61 \\
        --out benchmarks/results/bench_mcts_strength/runs_mcts-drl-myopic.csv
"""

from __future__ import annotations

import argparse
import subprocess
import time
import types
from unittest import mock

import numpy as np
import pandas as pd

#: The columns a replayed run must reproduce exactly.
SAME = ["passed", "moves_used", "goals_cleared", "reward"]


def _same(a: pd.DataFrame, b: pd.DataFrame) -> np.ndarray:
    """Rows of ``a`` and ``b`` (aligned) equal in every :data:`SAME` column."""
    same = np.ones(len(a), dtype=bool)
    for column in SAME:
        same &= a[column].to_numpy() == b[column].to_numpy()
    return same


def rollout_policy_at(rev: str):
    """``spec -> (game, rng) -> tap``: the DRL rollout policy of git revision ``rev`` (its
    ``NumpyPolicyHead``; tap weights ``exp(logits - max)`` over the 1 024 taps, as there)."""
    from sbi_churn.agents.players import _masked_draw, _policy, observe

    source = subprocess.run(
        ["git", "show", f"{rev}:agents/networks.py"], capture_output=True, text=True, check=True
    ).stdout
    module = types.ModuleType(f"networks_{rev}")
    # Its one relative import only checks that torch is installed.
    code = compile(source.replace("from . import _extras", "import torch as _extras"), rev, "exec")
    exec(code, module.__dict__)

    def factory(spec):
        policy = _policy(spec.checkpoint, spec.game)
        head = module.NumpyPolicyHead(policy.agent)

        def rollout_policy(game, rng):
            obs = observe(spec, game, policy.obs_mode)
            logits = head(obs["image"], obs["vector"]).astype(np.float64)
            return _masked_draw(game, np.exp(logits - np.maximum.reduce(logits)).cumsum(), rng)

        return rollout_policy

    return factory


def compare(new: pd.DataFrame, reference: pd.DataFrame) -> str:
    """The report: runs equal to their reference row, and pass rate and goals-cleared share
    of both per level and overall (reference binomial standard errors beside them)."""
    key = ["level", "run"]
    both = new.merge(reference, on=key, suffixes=("", "_ref"), validate="one_to_one")
    if both.empty:
        return "no replayed run has a reference row"
    same = _same(both, both[[f"{c}_ref" for c in SAME]].set_axis(SAME, axis=1))
    lines = [
        f"{int(same.sum())} of {len(both)} runs equal their reference row ({', '.join(SAME)}); "
        f"{len(new) - len(both)} runs without a reference row"
    ]
    for column in ("goals_cleared", "goals_cleared_ref"):
        both[column.replace("goals_cleared", "share")] = both[column] / both["goals_required"]
    lines.append(
        f"{'level':>6s} {'runs':>4s}  {'pass new':>8s} {'pass ref':>8s} {'2 SE':>5s}  "
        f"{'goals new':>9s} {'goals ref':>9s} {'2 SE':>5s}  within"
    )
    groups = [(str(level), g) for level, g in both.groupby("level")] + [("all", both)]
    for name, g in groups:
        n = len(g)
        p_new, p_ref = g["passed"].mean(), g["passed_ref"].mean()
        se_pass = np.sqrt(p_ref * (1 - p_ref) / n)
        s_new, s_ref = g["share"].mean(), g["share_ref"].mean()
        se_share = g["share_ref"].std(ddof=1) / np.sqrt(n) if n > 1 else np.nan
        within = abs(p_new - p_ref) <= 2 * se_pass and abs(s_new - s_ref) <= 2 * se_share
        if p_new == p_ref and s_new == s_ref:
            within = True  # identical figures, whatever the standard error
        lines.append(
            f"{name:>6s} {n:4d}  {p_new:8.3f} {p_ref:8.3f} {2 * se_pass:5.3f}  "
            f"{s_new:9.3f} {s_ref:9.3f} {2 * se_share:5.3f}  {'yes' if within else 'NO'}"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--agent", default="mcts-drl-myopic")
    parser.add_argument("--checkpoint", default="agents/checkpoints/ppo_ladder")
    parser.add_argument("--reference", required=True, help="Runs table of the earlier planner")
    parser.add_argument("--levels", default=None, help="comma-separated levels")
    parser.add_argument("--hardest", type=int, default=None, help="the N hardest levels")
    parser.add_argument("--runs", default="0-19", help="run indices, a range FIRST-LAST")
    parser.add_argument("--out", required=True, help="Runs table of this planner (resumable)")
    parser.add_argument(
        "--minutes", type=float, default=None, help="start no run round after this long"
    )
    parser.add_argument(
        "--attribute", default=None, help="replay differing runs with this revision's planner"
    )
    args = parser.parse_args()
    import torch

    torch.set_num_threads(1)
    from sbi_churn.agents.chunks import play_chunk
    from sbi_churn.agents.players import AgentSpec, one_blas_thread
    from sbi_churn.agents.runner import RunStore

    from sbi_churn.tables.io import read_runs

    one_blas_thread()
    if args.levels:
        levels = [int(v) for v in args.levels.split(",")]
    else:
        from importlib.resources import files

        from sbi_churn.studies.table2 import hardest_levels

        human = pd.read_csv(files("sbi_churn.data.benchmark") / "human.csv")
        levels = hardest_levels(human, n=args.hardest or 20)
    first, _, last = args.runs.partition("-")
    runs = range(int(first), int(last or first) + 1)
    spec = AgentSpec(args.agent, checkpoint=args.checkpoint)
    reference = read_runs(args.reference)
    reference = reference[reference["agent"] == args.agent]
    store = RunStore(args.out)
    done = store.done(spec.name, spec.extras())
    start = time.monotonic()
    for run in runs:  # a round: this run of every level
        if args.minutes is not None and time.monotonic() - start > 60 * args.minutes:
            print(f"stopped before run {run} of every level (--minutes {args.minutes:g})")
            break
        for level in levels:
            if (level, run) not in done:
                store.write_chunk(play_chunk(spec, level, (run,)))
    table = store.finalise()
    played = table[(table["agent"] == args.agent) & table["level"].isin(levels)]
    played = played[played["run"].isin(runs)]
    print(f"{args.agent}, levels {','.join(map(str, levels))}, runs {args.runs}: {len(played)}")
    print(f"reference {args.reference}")
    print(f"wall per run: mean {played['wall_s'].mean():.1f} s")
    print(compare(played, reference))
    if args.attribute:
        attribute(args, spec, played, reference)


def attribute(args, spec, played: pd.DataFrame, reference: pd.DataFrame) -> None:
    """Replay the runs that differ from their reference row with revision
    ``args.attribute``'s planner (stored beside ``--out``), and print how many equal the new
    planner's rows."""
    from sbi_churn.agents import players
    from sbi_churn.agents.chunks import play_chunk
    from sbi_churn.agents.runner import RunStore

    key = ["level", "run"]
    both = played.merge(reference, on=key, suffixes=("", "_ref"), validate="one_to_one")
    differ = both[~_same(both, both[[f"{c}_ref" for c in SAME]].set_axis(SAME, axis=1))]
    out = args.out.replace(".csv", f"_{args.attribute}.csv")
    store = RunStore(out)
    done = store.done(spec.name, spec.extras())
    with mock.patch.object(players, "drl_rollout_policy", rollout_policy_at(args.attribute)):
        for level, run in zip(differ["level"], differ["run"], strict=True):
            if (int(level), int(run)) not in done:
                store.write_chunk(play_chunk(spec, int(level), (int(run),)))
    if differ.empty:
        return
    old = store.finalise().merge(differ[key], on=key)
    mine = differ.merge(old[key], on=key)
    mine, old = mine.sort_values(key), old.sort_values(key)
    same = int(_same(mine, old).sum())
    print(
        f"{len(differ)} runs differ from their reference row; replayed with the planner of "
        f"{args.attribute} on today's game ({out}): {same} of {len(old)} equal the new planner's"
    )


if __name__ == "__main__":
    main()
