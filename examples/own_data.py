"""Bring your own data: predictions with intervals from two CSV files of your own.

``examples/data/runs.csv`` stands for your AI players' plays of every level (released and new),
``examples/data/human.csv`` for your telemetry of the released levels (here levels 1-9 of 12).
Both are tiny simulated tables; replace the paths with yours. The script validates them,
computes F3 features, fits the Bayesian population model and writes one row per level with
90 % credible intervals, the new levels (without telemetry) included.

    python examples/own_data.py --runs my_runs.csv --human my_human.csv --agent ppo
    python examples/own_data.py --quick        # the bundled tiny tables, a rough fit
"""

from __future__ import annotations

from pathlib import Path

from _settings import predictor, sampler_arguments

from sbi_churn import read_human, read_runs, write_table
from sbi_churn.features import compute_features

DATA = Path(__file__).resolve().parent / "data"


def main() -> None:
    parser = sampler_arguments(__doc__.splitlines()[0])
    parser.add_argument("--runs", type=Path, default=DATA / "runs.csv")
    parser.add_argument("--human", type=Path, default=DATA / "human.csv")
    parser.add_argument("--agent", default="ppo", help="whose runs give the features")
    parser.add_argument("--out", type=Path, default=Path("own-data-predictions.csv"))
    args = parser.parse_args()

    runs = read_runs(args.runs)  # validates: one clear error naming file, row and column
    n_levels = int(runs["level"].max())
    human = read_human(args.human, n_levels=n_levels)
    features = compute_features(runs, args.agent, "F3", human=human)

    model = predictor(args).fit(features, human)
    table = model.predict(features, interval=0.9)
    table["telemetry"] = table.index.isin(human["level"])
    write_table(table.reset_index(), args.out)

    columns = ["pass_rate", "pass_rate_lo", "pass_rate_hi", "churn_rate", "churn_rate_lo"]
    print(table[[*columns, "churn_rate_hi", "telemetry"]].round(4).to_string())
    print(f"Wrote {args.out} ({len(table)} levels, {int((~table['telemetry']).sum())} new).")


if __name__ == "__main__":
    main()
