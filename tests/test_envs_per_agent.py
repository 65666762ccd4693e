"""Several envs per agent (``env.num_envs`` = E): each env keeps its own stretch of its agent's replay,
every count sums the agent's E envs, and the population contract holds (K agents train bit-identically
to each alone, stop and resume is exact)."""

from __future__ import annotations

import signal

import numpy as np
import pytest
import torch

from conftest import SMOKE
from dqnrepro.checkpoint import load_checkpoint
from dqnrepro.replay import PrioritizedReplay, UniformReplay
from dqnrepro.seeding import env_seeds, stream_seed

STACK, FRAME = 3, (2, 2)


def _stream(rng: np.random.Generator, steps: int, frame_stack: bool):
    """One env's transitions: random observations (stacks that shift by one frame), rewards, and episode
    ends (terminated or truncated) now and then, the stack restarting with zero frames after an end."""
    frames = [np.zeros(FRAME, np.float32)] * (STACK - 1) + [rng.random(FRAME).astype(np.float32)]
    out = []
    for _ in range(steps):
        new = rng.random(FRAME).astype(np.float32)
        obs = np.stack(frames[-STACK:]) if frame_stack else rng.random(4).astype(np.float32)
        nxt = np.stack([*frames[-STACK + 1 :], new]) if frame_stack else rng.random(4).astype(np.float32)
        terminated, truncated = rng.random() < 0.1, rng.random() < 0.05
        out.append((obs, int(rng.integers(2)), float(rng.random()), nxt, terminated, truncated))
        frames.append(new)
        if terminated or truncated:
            frames = [np.zeros(FRAME, np.float32)] * (STACK - 1) + [rng.random(FRAME).astype(np.float32)]
    return out


def _replay(kind, capacity, shape, frame_stack, E):
    extra = {"alpha": 0.6} if kind is PrioritizedReplay else {}
    return kind(
        capacity, 1, shape, torch.float32, "cpu", [np.random.default_rng(0)], 3, 0.9, frame_stack, E, **extra
    )


@pytest.mark.parametrize("frame_stack", [False, True], ids=["whole", "stacked"])
def test_each_env_keeps_its_own_stretch_of_the_ring(frame_stack):
    # E = 3 envs in one replay (3-step windows, a ring that wraps) gather, at env e's i-th slot, exactly
    # what a replay of env e alone gathers at its slot i: no n-step window, frame stack or episode end
    # mixes two envs' steps
    E, per_env, steps = 3, 10, 27
    shape = (STACK, *FRAME) if frame_stack else (4,)
    stack = STACK if frame_stack else 0
    streams = [_stream(np.random.default_rng(e), steps, frame_stack) for e in range(E)]
    shared = _replay(UniformReplay, per_env * E, shape, stack, E)
    alone = [_replay(UniformReplay, per_env, shape, stack, 1) for _ in range(E)]
    for t in range(steps):
        columns = list(zip(*(s[t] for s in streams), strict=True))  # per field, the E envs' values
        shared.add(*(np.array(c) for c in columns))
        for e in range(E):
            alone[e].add(*(np.array([v]) for v in streams[e][t]))
    assert shared.size == per_env * E and shared.written == steps * E
    for e in range(E):
        own_slots = np.arange(per_env)[None]
        ours, theirs = shared.gather(own_slots * E + e), alone[e].gather(own_slots)
        for name in ("obs", "action", "reward", "next_obs", "terminated", "truncated", "n_steps"):
            assert torch.equal(getattr(ours, name), getattr(theirs, name)), (e, name)


def test_prioritized_replay_counts_every_env_step_and_prioritises_each_new_slot():
    E = 4
    replay = _replay(PrioritizedReplay, 40, (4,), 0, E)
    replay.beta_steps = 100
    for t in range(5):
        obs = np.random.default_rng(t).random((E, 4)).astype(np.float32)
        replay.add(obs, np.zeros(E, int), np.ones(E), obs, np.zeros(E, bool), np.zeros(E, bool))
    assert replay.env_steps == 20 and replay.beta == pytest.approx(0.4 + 0.6 * 20 / 100)
    leaves = replay.tree.leaves(np.arange(40)[None])[0]
    assert (leaves[:20] == 1.0).all() and (leaves[20:] == 0.0).all()  # max priority 1 ** alpha
    assert replay.tree.total()[0] == pytest.approx(20.0)


def test_a_capacity_that_is_not_a_multiple_of_the_envs_is_refused_by_name():
    with pytest.raises(ValueError, match=r"capacity \(10\) must be a multiple of env.num_envs \(4\)"):
        UniformReplay(10, 1, (4,), envs_per_agent=4)


def test_env_zero_keeps_the_env_streams_seed_and_the_others_differ():
    seeds = env_seeds(7, 4)
    assert seeds[0] == stream_seed(7, "env") and len(set(seeds)) == 4
    assert env_seeds(7, 2) == seeds[:2]  # a larger E adds envs, never reseeds the first ones


E4 = ["env.num_envs=4", *SMOKE, "eval.episodes=3"]
POPULATION_PRESETS = {
    "uniform_1step": ["+experiment=cartpole_corrected", "budget.env_steps=800"],
    "per_3step": [
        "+experiment=cartpole_corrected",
        "replay=prioritized",
        "replay.n_step=3",
        "replay.capacity=2000",
        "budget.env_steps=800",
    ],
    "minatar": [
        "+experiment=minatar_dqn",
        "budget.env_steps=400",
        "replay.capacity=1000",
        "agent.learning_starts=100",
        "eval.episodes=1",
    ],
}


@pytest.mark.parametrize("preset", POPULATION_PRESETS, ids=list(POPULATION_PRESETS))
def test_agents_with_four_envs_each_train_in_a_population_as_each_alone(train, preset):
    args = [*E4, *POPULATION_PRESETS[preset]]
    population = train([*args, "num_seeds=2", "seed=40"], study=f"e4-pop-{preset}")
    alone = train([*args, "num_seeds=1", "seed=41"], study=f"e4-alone-{preset}")
    ours, theirs = population.agents[1], alone.agents[0]
    np.testing.assert_array_equal(ours.episode_returns, theirs.episode_returns)
    assert ours.final_eval_mean == theirs.final_eval_mean
    weights = [load_checkpoint(a.checkpoint)["online"] for a in (ours, theirs)]
    for name, tensor in weights[0].items():
        assert torch.equal(tensor, weights[1][name]), name
    # the budget counts the agent's env steps over its four envs
    budget = next(int(a.split("=")[1]) for a in reversed(args) if a.startswith("budget.env_steps="))
    assert ours.summary["env_steps"] == budget
    assert not np.array_equal(population.agents[0].episode_returns, ours.episode_returns)


def test_every_count_sums_the_agents_envs(train, client):
    # E = 4, budget 1002 (not a multiple of 4): the agent ends at the first iteration at or past it,
    # 1004 env steps; learning from 64 env steps on, one update per crossing of a multiple of
    # train_every = 8 (every second iteration): iterations at 64, 72, ..., 1000
    result = train(
        ["+experiment=cartpole_corrected", *E4, "budget.env_steps=1002", "agent.train_every=8"],
        study="e4-counts",
    )
    summary = result.agents[0].summary
    assert summary["env_steps"] == 1004
    assert summary["updates"] == len(range(64, 1004 + 1, 8))
    lengths = [m.value for m in client.get_metric_history(result.agents[0].run_id, "episode/length")]
    assert len(lengths) == summary["episodes"] and sum(lengths) <= 1004  # four envs' episodes, all counted
    assert sum(lengths) > 1004 - 4 * 500


def test_a_refilling_population_with_four_envs_each_trains_every_seed_as_alone(train):
    args = ["+experiment=cartpole_paper", *E4, "budget.env_steps=null", "budget.episodes=30"]
    refilled = train([*args, "num_seeds=2", "population_size=1", "seed=50"], study="e4-refill")
    for k, seed in enumerate((50, 51)):
        alone = train([*args, "num_seeds=1", f"seed={seed}"], study=f"e4-refill-alone{seed}")
        np.testing.assert_array_equal(refilled.agents[k].episode_returns, alone.agents[0].episode_returns)
        assert refilled.agents[k].final_eval_mean == alone.agents[0].final_eval_mean


def test_a_job_with_four_envs_each_stopped_and_resumed_equals_the_uninterrupted_job(tmp_path):
    from test_refill import _finish, _same_outputs, _train, _wait_for_glob  # real processes and signals

    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    args = [
        *SMOKE,
        "+experiment=cartpole_corrected",
        "replay=prioritized",
        "replay.n_step=3",
        "env.num_envs=4",
        "budget.env_steps=4000",
        "num_seeds=2",
        "checkpoint.every_env_steps=1000",
        "logging.progress=false",
        f"tracking_uri={uri}",
    ]
    _finish(_train([*args, f"output_dir={tmp_path / 'A'}", "study=A"], tmp_path))
    b = _train([*args, f"output_dir={tmp_path / 'B'}", "study=B"], tmp_path)
    _wait_for_glob(tmp_path / "B", "checkpoint.json", b)
    b.send_signal(signal.SIGTERM)
    _finish(b, expect=128 + signal.SIGTERM)
    stopped = torch.load(tmp_path / "B" / "checkpoint.pt", weights_only=True)
    assert 0 < stopped["env_step"] < 4000 and stopped["env_step"] % 4 == 0
    assert stopped["obs"].shape[0] == 8 and len(stopped["envs"]) == 8  # 2 agents x 4 envs
    _finish(_train([*args, f"resume={tmp_path / 'B' / 'checkpoint.pt'}"], tmp_path))
    _same_outputs(tmp_path / "A", tmp_path / "B", (0, 1))


SOLVES_SOON = [  # a low bar the greedy policy reaches within a few thousand env steps
    "+experiment=cartpole_corrected",
    *SMOKE,
    "env.solved_score=40",
    "budget.env_steps=6000",
    "eval.every_env_steps=400",
    "eval.episodes=3",
    "num_seeds=2",
]


def test_stop_when_solved_ends_an_agent_at_its_first_periodic_eval_at_the_threshold(train, client):
    # E = 4 with stop_when_solved: each agent ends at the first periodic evaluation whose mean reached
    # the threshold, then gets its final evaluation; its time to solve is that evaluation's moment
    result = train([*SOLVES_SOON, "env.num_envs=4", "budget.stop_when_solved=true"], study="stop-solved")
    for agent in result.agents:
        s = agent.summary
        evals = [(m.step, m.value) for m in client.get_metric_history(agent.run_id, "eval/return_mean")]
        first_hit = s["env_steps"]  # where it stopped: the periodic eval there and the final one
        assert first_hit < 6000 and first_hit % 400 == 0
        assert all(value < 40 for step, value in evals if step < first_hit), "it stopped at its first hit"
        assert any(value >= 40 for step, value in evals if step == first_hit)
        assert max(step for step, _ in evals) == first_hit  # nothing after it
        assert s["core_s"] > 0
        if s["solved"]:  # the final evaluation on fresh episodes decides
            assert s["time_to_solve_env_steps"] == first_hit
            assert 0 < s["time_to_solve_core_s"] <= s["core_s"]
            assert (
                0 < s["time_to_solve_wall_s"] <= s["wall_time_s"] + 1.0
            )  # wall_time_s: before the final eval
        else:
            assert "time_to_solve_env_steps" not in s


def test_a_stop_score_above_the_threshold_trains_on_past_it_and_time_to_solve_keeps_the_threshold(
    train, client
):
    # the bar to stop at out of reach: agents that reach the solved score (40) train on to their budget
    # (with the default bar they stop there: the test above), and their time to solve is still their
    # first periodic eval >= 40
    args = [*SOLVES_SOON, "budget.env_steps=3000", "budget.stop_when_solved=true", "budget.stop_score=1e6"]
    result = train(args, study="stop-score")
    reached = 0
    for agent in result.agents:
        s = agent.summary
        assert s["env_steps"] == 3000
        evals = [(m.step, m.value) for m in client.get_metric_history(agent.run_id, "eval/return_mean")]
        hits = sorted(step for step, value in evals if value >= 40 and step < 3000)
        reached += bool(hits)
        if s["solved"] and hits:
            assert s["time_to_solve_env_steps"] == hits[0]
    assert reached, "no agent reached 40 before its budget: the bars were not told apart"


def test_time_to_solve_is_measured_without_stopping(train):
    result = train([*SOLVES_SOON, "budget.env_steps=3000"], study="solve-times")
    solved = [a.summary for a in result.agents if a.summary["solved"]]
    assert solved, "the low bar should be reached"
    for s in solved:
        assert s["env_steps"] == 3000  # trained on to its budget
        at_end = s["time_to_solve_env_steps"] == 3000  # no periodic evaluation reached it: the whole run
        assert s["time_to_solve_env_steps"] % 400 == 0 or at_end
        assert s["time_to_solve_core_s"] < s["core_s"] or at_end


@pytest.mark.parametrize("learner", ["c51", "qr", "iqn"])
def test_every_learner_with_three_envs_per_agent_trains_in_a_population_as_alone(train, learner):
    from conftest import SMALL_DISTRIBUTIONAL

    args = [
        "+experiment=cartpole_corrected",
        *SMOKE,
        "env.num_envs=3",
        "replay.capacity=3000",
        "network.noisy=true",
    ]
    args.append("budget.env_steps=600")
    args += SMALL_DISTRIBUTIONAL[learner]
    population = train([*args, "num_seeds=2", "seed=70"], study=f"e3-{learner}")
    alone = train([*args, "num_seeds=1", "seed=71"], study=f"e3-{learner}-alone")
    np.testing.assert_array_equal(population.agents[1].episode_returns, alone.agents[0].episode_returns)
    assert population.agents[1].summary["env_steps"] == 600


def test_atari_with_two_envs_per_agent_keeps_each_envs_frame_stacks(train):
    result = train(
        [
            "+experiment=nature_dqn",
            "env.num_envs=2",
            "budget.env_steps=600",
            "agent.learning_starts=200",
            "exploration.warmup_steps=0",
            "replay.capacity=1000",
            "eval.episodes=0",
            "logging.train_every_env_steps=200",
        ]
    )
    (agent,) = result.agents
    # train_every 4 with two envs: due every second iteration, from env step 200 to 600
    assert agent.summary["env_steps"] == 600 and agent.summary["updates"] == (600 - 200) // 4 + 1
    replay = load_checkpoint(agent.checkpoint)["replay"]
    assert replay["frames"].shape == (1, 1000, 84, 84) and replay["latest_next"].shape == (1, 2, 84, 84)
