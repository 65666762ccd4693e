"""A job's result, and what it says of it at the end.

    TrainResult     what the agents reached (returned by ``train.run_training``)
    report(result)  the end lines: each seed's greedy evaluation and training, where its files and runs
                    are, then the verdict
    verdict(result) the last line: solved or not, by the final greedy evaluation against env.solved_score

The paper's success rate is named for what it measures (the share of *training* episodes at the env's
success score) beside the greedy evaluation that decides the verdict, so the two never read as one.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dqnrepro.costs import solve_cost, solved_count
from dqnrepro.state import AgentResult
from dqnrepro.summary import iqm
from dqnrepro.tracking import where_to_look


@dataclass
class TrainResult:
    experiment_name: str
    study: str
    variant: str
    tracking_uri: str
    experiment_id: str
    output_dir: Path
    wall_time_s: float
    env_steps: int  # per agent (the loop's steps; with population_size < num_seeds the longest agent's)
    agents: list[AgentResult] = field(default_factory=list)  # the agents that finished their budget
    failed: dict[int, str] = field(default_factory=dict)  # seed -> reason, for agents that diverged
    objective_name: str = "iqm"
    env_id: str = ""
    solved_score: float = float("nan")  # env.solved_score, against each agent's final greedy eval
    eval_episodes: int = 0
    success_score: float = float(
        "nan"
    )  # env.success_score: a training episode at it is a success (the paper's)

    @property
    def objective(self) -> float:
        """What a sweeper optimises: the IQM (or mean) over seeds of the final evaluation, or, for
        ``unsolved_then_core_s``, the seeds' cost of a solve (see ``solve_cost``)."""
        if self.objective_name == "unsolved_then_core_s":
            return solve_cost(self.agents, len(self.failed))
        evals = np.array([a.final_eval_mean for a in self.agents])
        return float(evals.mean()) if self.objective_name == "mean" else iqm(evals)


def report(result: TrainResult) -> str:
    lines = [
        f"experiment {result.experiment_name!r}, study {result.study!r}, variant {result.variant!r}",
        f"  {len(result.agents)} agent(s), {result.env_steps} env steps each, {result.wall_time_s:.1f} s",
    ]
    for a in result.agents:
        s = a.summary
        lines.append(
            f"  seed {a.seed}: greedy eval {a.final_eval_mean:.1f} +- {a.final_eval_std:.1f} "
            f"({'solved' if s.get('solved') else 'not solved'}), training episodes at "
            f"{result.success_score:g}: {s.get('success_rate', 0):.1%} (the paper's success rate), "
            f"last-100 training mean {s.get('last100_mean', 0):.1f}, run {a.run_id}"
        )
    for seed, reason in result.failed.items():
        lines.append(f"  seed {seed}: FAILED, {reason}")
    evals = np.array([a.final_eval_mean for a in result.agents])
    lines.append(f"  final greedy eval over seeds: IQM {iqm(evals):.1f}, mean {evals.mean():.1f}")
    lines += where_to_look(result.tracking_uri, result.experiment_id)
    lines += files_lines(result)
    lines.append(verdict(result))
    return "\n".join(lines)


def files_lines(result: TrainResult) -> list[str]:
    """Where each agent's files are, as real paths: one agent's policy, checkpoint and videos; for several,
    their folders."""
    if len(result.agents) != 1:
        folders = [str(a.checkpoint.parent) for a in result.agents]
        shown = folders if len(folders) <= 3 else [folders[0], "...", folders[-1]]
        return [f"  agents' files (policy.pt, checkpoint.pt, episodes.csv): {', '.join(shown)}"]
    [a] = result.agents
    folder = a.checkpoint.parent
    lines = [f"  policy: {folder / 'policy.pt'}", f"  checkpoint: {a.checkpoint}"]
    lines += [f"  video: {gif}" for gif in sorted(Path(folder).glob("eval_video*.gif"))]
    return lines


def verdict(result: TrainResult) -> str:
    """The last line: solved or not, by the final greedy evaluation against env.solved_score."""
    threshold = f"{result.solved_score:g} (env.solved_score)"
    took = f"in {result.wall_time_s:.1f} s of training and evaluation"
    seeds = len(result.agents) + len(result.failed)
    solved = solved_count(result.agents)
    if seeds == 1 and result.agents:
        [a] = result.agents
        return (
            f"{result.env_id}: {'SOLVED' if solved else 'NOT SOLVED'}, greedy eval {a.final_eval_mean:.1f} "
            f"+- {a.final_eval_std:.1f} over {result.eval_episodes} episodes {'>=' if solved else '<'} "
            f"{threshold}, {took}"
        )
    return (
        f"{result.env_id}: {'SOLVED' if solved == seeds else 'NOT SOLVED'}, {solved}/{seeds} seeds solved "
        f"(a greedy eval over {result.eval_episodes} episodes >= {threshold}), {took}"
    )
