"""An Optuna study's trials as a CSV and a Markdown table of the best, for a search's results page.

    python benchmarks/search_trials.py --storage sqlite:///benchmarks/results/lunarlander_solve_cost.db \
        --study lunarlander_solve_cost --csv benchmarks/results/lunarlander_search_trials.csv --best 10

Every trial goes to the CSV (its number, state, value, params and its batch's wall seconds: a trial is
asked and told with its batch-mates, so its duration is its batch's); the best completed trials are
printed as a Markdown table. For the objective ``unsolved_then_core_s`` the value is split into its two
readings: seeds unsolved and core seconds per solved seed (see dqnrepro.costs.solve_cost).

Before a piece of the search runs, two chores on the same study:

    --fail-stale          trials a cut-off piece left RUNNING are marked FAIL (not counted, not resumed)
    --enqueue FILE.yaml   informed trials (a list of {why: ..., params: {...}}) are queued (the study
                          created if new, --direction minimize): the next `-m ... +hparams_search=...`
                          piece runs them first, then the sampler goes on
"""

from __future__ import annotations

import argparse

import optuna
import pandas as pd
import yaml

from dqnrepro.costs import SOLVE_COST_SCALE


def trials_table(study: optuna.Study) -> pd.DataFrame:
    rows = []
    for t in study.trials:
        ended = t.state == optuna.trial.TrialState.COMPLETE  # a FAIL marked later has no batch time
        rows.append(
            {
                "trial": t.number,
                "state": t.state.name,
                "value": t.value,
                "batch_wall_s": (t.datetime_complete - t.datetime_start).total_seconds() if ended else None,
                "why": t.user_attrs.get("why", ""),
                **t.params,
            }
        )
    return pd.DataFrame(rows)


def split_solve_cost(table: pd.DataFrame) -> pd.DataFrame:
    """``unsolved`` and ``core_s_per_solved`` from the objective's one number."""
    out = table.copy()
    out.insert(3, "unsolved", out["value"] // 1)
    out.insert(4, "core_s_per_solved", (out["value"] % 1) * SOLVE_COST_SCALE)
    return out


def fail_stale(study: optuna.Study) -> list[int]:
    """Mark trials a cut-off piece left RUNNING as FAIL, so no later piece counts them."""
    stale = [t for t in study.trials if t.state == optuna.trial.TrialState.RUNNING]
    for t in stale:
        study.tell(t.number, state=optuna.trial.TrialState.FAIL)
    return [t.number for t in stale]


def enqueue(study: optuna.Study, path: str) -> int:
    """Queue the informed trials of a YAML file that the study lacks; each ``why`` kept with its trial."""
    try:
        with open(path) as f:
            entries = yaml.safe_load(f)
    except (OSError, yaml.YAMLError) as err:
        raise SystemExit(f"{path}: not a readable YAML file ({err})") from None
    if not isinstance(entries, list) or not all(isinstance(e, dict) and "params" in e for e in entries):
        raise SystemExit(f"{path}: expected a list of entries, each {{why: ..., params: {{...}}}}")
    waiting = len(study.get_trials(states=(optuna.trial.TrialState.WAITING,)))
    for entry in entries:  # an entry already in the study (run or queued before) is skipped
        study.enqueue_trial(entry["params"], user_attrs={"why": entry.get("why", "")}, skip_if_exists=True)
    return len(study.get_trials(states=(optuna.trial.TrialState.WAITING,))) - waiting


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--storage", required=True, help="the study's RDB URL")
    parser.add_argument("--study", required=True, help="the study's name")
    parser.add_argument("--csv", help="write every trial here")
    parser.add_argument("--best", type=int, default=10, help="how many of the best to print")
    parser.add_argument("--solve-cost", action="store_true", help="the objective is unsolved_then_core_s")
    parser.add_argument("--fail-stale", action="store_true", help="mark RUNNING trials as FAIL")
    parser.add_argument("--enqueue", metavar="FILE", help="queue the informed trials of this YAML file")
    parser.add_argument(
        "--direction",
        default="minimize",
        choices=("minimize", "maximize"),
        help="a study --enqueue creates: the sweeper's direction",
    )
    args = parser.parse_args()
    if args.enqueue:  # a search's first piece: its study is created here, as the sweeper would
        optuna.create_study(
            study_name=args.study, storage=args.storage, direction=args.direction, load_if_exists=True
        )
    study = optuna.load_study(study_name=args.study, storage=args.storage)
    if args.fail_stale:
        print(f"marked FAIL (left RUNNING by a cut-off piece): {fail_stale(study)}")
    if args.enqueue:
        print(f"queued {enqueue(study, args.enqueue)} informed trials from {args.enqueue}")
    table = trials_table(study)
    if args.solve_cost:
        table = split_solve_cost(table)
    if args.csv:
        table.to_csv(args.csv, index=False)
    done = table[table["state"] == "COMPLETE"]
    ascending = study.direction == optuna.study.StudyDirection.MINIMIZE
    best = done.sort_values("value", ascending=ascending).head(args.best)
    print(f"{len(done)} of {len(table)} trials completed; the {len(best)} best:")
    print(best.drop(columns=["state"]).to_markdown(index=False, floatfmt=".4g"))


if __name__ == "__main__":
    main()
