"""Credible-interval churn predictions for new levels appended to a released sequence.

A studio has released levels 1..R with telemetry and designed levels R+1..R+N that nobody has
played; AI players have played all of them. Fit on the released sequence, then predict the
sequence with the new levels appended: released levels keep their fitted difficulty, new ones
draw their difficulty residual from its prior, so their intervals are wider by what the
features cannot explain. The tables are simulated (:mod:`sbi_churn.worlds.synthetic`), so the script
also prints the new levels' simulated telemetry, which the fit never saw.

    python examples/predict_new_levels.py --released 30 --new 6
    python examples/predict_new_levels.py --released 9 --new 3 --quick   # a rough look
"""

from __future__ import annotations

from _settings import predictor, sampler_arguments

from sbi_churn.features import compute_features
from sbi_churn.worlds.synthetic import AgentSpec, simulate_study


def main() -> None:
    parser = sampler_arguments(__doc__.splitlines()[0])
    parser.add_argument("--released", type=int, default=30, help="levels with telemetry")
    parser.add_argument("--new", type=int, default=6, help="new levels appended")
    parser.add_argument("--interval", type=float, default=0.9, help="credible-interval prob.")
    args = parser.parse_args()

    n_levels = args.released + args.new
    study = simulate_study(
        n_levels,
        agents={"ppo": AgentSpec(skill=0.5, runs=100, budget_factor=4.0)},
        n_players=5000,
        seed=args.seed,
    )
    features = compute_features(study.runs, "ppo", "F3")  # every level, released or not
    released = features[features["level"] <= args.released]
    telemetry = study.human[study.human["level"] <= args.released]

    model = predictor(args).fit(released, telemetry)
    table = model.predict(features, interval=args.interval)  # released + appended levels

    new = table.loc[table.index > args.released]
    truth = study.human.set_index("level").reindex(new.index)
    shown = new[["churn_rate", "churn_rate_lo", "churn_rate_hi", "pass_rate"]].copy()
    shown["simulated_churn"] = truth["churn_rate"]
    width = (
        (table["churn_rate_hi"] - table["churn_rate_lo"])
        .groupby(table.index > args.released)
        .mean()
    )
    print(f"New levels {args.released + 1}..{n_levels}, {args.interval:.0%} intervals:")
    print(shown.round(4).to_string())
    print(
        f"Mean churn interval width: released levels {width[False]:.4f}, "
        f"new levels {width[True]:.4f}."
    )


if __name__ == "__main__":
    main()
