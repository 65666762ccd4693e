"""PQN (learner=pqn, replay=rollout): Q(lambda) returns on hand-worked rollouts, the rollout store's
minibatches, the population contract (K agents as each alone, exact resume mid-rollout) and the
refusals of what does not fit together."""

from __future__ import annotations

import signal

import numpy as np
import pytest
import torch

from conftest import compose_config
from dqnrepro.checkpoint import load_checkpoint
from dqnrepro.clocks import Clock
from dqnrepro.collection import collector_of
from dqnrepro.collectors import ReplayCollector, RolloutCollector
from dqnrepro.config.schema import AgentSettings
from dqnrepro.errors import ConfigError
from dqnrepro.learners import UpdateStats
from dqnrepro.learners.pqn import q_lambda_returns
from dqnrepro.losses import discount
from dqnrepro.observers import Phases
from dqnrepro.replay import PrioritizedReplay, UniformReplay
from dqnrepro.rollout import RolloutStore
from dqnrepro.train import run_training


def _column(values, dtype=torch.float32):
    return torch.tensor(values, dtype=dtype).view(1, -1, 1)  # [K=1, T, E=1]


# One env, four steps, gamma 0.5, lambda 0.5: rewards 1 2 3 4, next-state values 10 20 30 40; the
# episode terminates at step 1, and the rollout ends at step 3 with a time-limit cut.
REWARD, VALUE = _column([1.0, 2.0, 3.0, 4.0]), _column([10.0, 20.0, 30.0, 40.0])
TERMINATED = _column([False, True, False, False], torch.bool)
TRUNCATED = _column([False, False, False, True], torch.bool)
ENDS = TERMINATED | TRUNCATED


def _returns(q_lambda, bootstrap_on_truncation=True):
    d = discount(0.5, TERMINATED, TRUNCATED, bootstrap_on_truncation)
    return q_lambda_returns(REWARD, d, VALUE, ENDS, q_lambda).flatten().tolist()


def test_q_lambda_returns_on_a_hand_worked_rollout():
    # G3 = 4 + 0.5 * 40 = 24 (a time-limit cut bootstraps from the true last state)
    # G2 = 3 + 0.5 * (0.5 * 30 + 0.5 * 24) = 16.5
    # G1 = 2 (terminated: nothing after it)
    # G0 = 1 + 0.5 * (0.5 * 10 + 0.5 * 2) = 4
    assert _returns(0.5) == [4.0, 2.0, 16.5, 24.0]
    # the seed paper's flaw, a cut taken as terminal: G3 = 4, G2 = 3 + 0.5 * (15 + 2) = 11.5
    assert _returns(0.5, bootstrap_on_truncation=False) == [4.0, 2.0, 11.5, 4.0]


def test_lambda_zero_is_the_one_step_target_and_lambda_one_is_monte_carlo():
    # lambda 0: r + d * V at every step
    assert _returns(0.0) == [1 + 0.5 * 10, 2.0, 3 + 0.5 * 30, 4 + 0.5 * 40]
    # lambda 1: rewards summed to the episode's or the rollout's end, bootstrapped only there
    assert _returns(1.0) == [1 + 0.5 * 2, 2.0, 3 + 0.5 * 24, 24.0]


def test_a_time_limit_inside_the_rollout_stops_the_chain_but_bootstraps():
    truncated = _column([False, True, False, False], torch.bool)
    terminated = torch.zeros_like(truncated)
    d = discount(0.5, terminated, truncated, True)
    got = q_lambda_returns(REWARD, d, VALUE, truncated, 0.5).flatten().tolist()
    # G3 = 24, G2 = 16.5, G1 = 2 + 0.5 * 20 = 12 (the next step is another episode's: no lambda part),
    # G0 = 1 + 0.5 * (0.5 * 10 + 0.5 * 12) = 6.5
    assert got == [6.5, 12.0, 16.5, 24.0]


def test_the_recursion_equals_the_lambda_weighted_mix_of_n_step_returns():
    # Without episode ends, G^lambda_t = (1 - lambda) sum_n lambda^(n-1) G^(n)_t, the last n-step return
    # (to the rollout's end) taking the remaining weight lambda^(N-1): the definition, computed directly
    rng = np.random.default_rng(3)
    T, gamma, lam = 7, 0.9, 0.7
    r, v = rng.normal(size=T), rng.normal(size=T)
    expected = []
    for t in range(T):
        horizon = T - t
        n_step = [
            sum(gamma**i * r[t + i] for i in range(n)) + gamma**n * v[t + n - 1]
            for n in range(1, horizon + 1)
        ]
        weights = [(1 - lam) * lam ** (n - 1) for n in range(1, horizon)] + [lam ** (horizon - 1)]
        expected.append(sum(w * g for w, g in zip(weights, n_step, strict=True)))
    no_end = torch.zeros((1, T, 1), dtype=torch.bool)
    got = q_lambda_returns(
        torch.tensor(r).view(1, T, 1),
        torch.full((1, T, 1), gamma, dtype=torch.float64),
        torch.tensor(v).view(1, T, 1),
        no_end,
        lam,
    )
    np.testing.assert_allclose(got.flatten().numpy(), expected, rtol=1e-12)


def _store(K=2, T=4, E=3, epochs=2, minibatches=3):
    return RolloutStore(
        T,
        epochs,
        minibatches,
        num_agents=K,
        obs_shape=(2,),
        obs_dtype=torch.float32,
        device=torch.device("cpu"),
        sample_generators=[np.random.default_rng(k) for k in range(K)],
        envs_per_agent=E,
    )


class NamingLearner:
    """A learner over rollouts whose targets name their transitions (ten times the reward) and whose
    update keeps each minibatch it learns from (what the collector hands it, in order)."""

    def __init__(self) -> None:
        self.batches: list = []

    def rollout_targets(self, rollout):
        return rollout.reward * 10

    def take_acting_values(self):
        return None  # it keeps none: its targets are computed from the rollout alone

    def update(self, batch, rows=None):
        self.batches.append(batch)
        return UpdateStats(torch.zeros(2), torch.zeros(2))


class Window:
    def __init__(self) -> None:
        self.added = 0

    def add(self, stats, rows=None) -> None:
        self.added += 1


def test_each_epoch_learns_every_transition_once_with_its_own_target():
    """The rollout collector's learning phase: the learner's targets over the full rollout, then each
    epoch a fresh permutation per agent cut into minibatches, each transition once with its target."""
    K, T, E = 2, 4, 3
    store, learner = _store(K, T, E), NamingLearner()
    collector = store.collector(store, learner, AgentSettings())
    for t in range(T):
        ids = np.arange(K * E, dtype=np.float32) + 100 * t  # transition id: agent, env and step
        store.add(
            np.stack([ids, ids], 1),
            np.zeros(K * E, np.int64),
            ids,
            np.stack([ids, ids], 1),
            np.zeros(K * E, bool),
            np.zeros(K * E, bool),
        )
    updates = collector.updates
    assert updates.every == T * E and updates.batch_size == T * E // 3 and updates.steps == 6
    window = Window()
    collector.learn(Clock.of_rows([T * E] * K), window, Phases([], None))
    assert len(learner.batches) == window.added == 6
    epochs = []
    for seen in (learner.batches[:3], learner.batches[3:]):
        rewards = torch.cat([b.reward for b in seen], dim=1)  # [K, T * E]
        for b in seen:
            assert torch.equal(b.target, b.reward * 10) and torch.equal(b.obs[..., 0], b.reward)
        for k in range(K):  # each agent draws only its own transitions, each once per epoch
            own = sorted(float(i + 100 * t) for t in range(T) for i in range(k * E, (k + 1) * E))
            assert sorted(rewards[k].tolist()) == own
        epochs.append(rewards)
    assert not torch.equal(epochs[0], epochs[1])  # a fresh permutation per epoch
    assert len(store) == 0  # the phase is over: the next rollout begins
    with pytest.raises(RuntimeError, match="full rollout"):
        store.permutation()


def test_the_store_type_not_the_option_name_chooses_the_collector():
    assert RolloutStore.collector is RolloutCollector
    assert UniformReplay.collector is PrioritizedReplay.collector is ReplayCollector
    assert collector_of("dqnrepro.rollout.RolloutStore") is RolloutCollector


PQN = [
    "learner=pqn",
    "replay=rollout",
    "loss=mse",
    "optimizer=adam",
    "lr_schedule=linear_budget",
    "env.num_envs=4",
    "replay.num_steps=16",
    "replay.num_minibatches=2",
    "replay.update_epochs=2",
    "exploration.decay_steps=1000",
    "eval.episodes=2",
    "logging.train_every_env_steps=256",
]


def test_agents_train_in_a_population_as_each_alone(train):
    args = [*PQN, "budget.env_steps=3200"]
    population = train([*args, "num_seeds=3", "seed=60"], study="pqn-pop")
    alone = train([*args, "num_seeds=1", "seed=62"], study="pqn-alone")
    ours, theirs = population.agents[2], alone.agents[0]
    np.testing.assert_array_equal(ours.episode_returns, theirs.episode_returns)
    assert ours.final_eval_mean == theirs.final_eval_mean
    weights = [load_checkpoint(a.checkpoint)["online"] for a in (ours, theirs)]
    for name, tensor in weights[0].items():
        assert torch.equal(tensor, weights[1][name]), name
    # 3200 env steps = 50 rollouts of 16 x 4, each two epochs of two minibatches
    assert ours.summary["updates"] == 50 * 4
    assert not np.array_equal(population.agents[0].episode_returns, ours.episode_returns)


def test_targets_from_the_acting_values_equal_the_plain_pass_over_the_rollout(train):
    """fast_paths=true keeps each step's acting values as the previous step's next-state values and
    recomputes only episodes' last states (here cut by a 20-step limit, so bootstrapped) and the rollout's
    last; fast_paths=false runs the whole pass over the rollout. Equal to 1e-5 (bit for bit where a row's
    product does not depend on how many rows are computed with it, as on the CPUs tried: AVX2, AVX-512)."""
    args = [*PQN, "network.layer_norm=true", "env.max_episode_steps=20", "budget.env_steps=1600", "seed=5"]
    fast, plain = (
        train([*args, f"fast_paths={f}"], study=f"pqn-acted-{f}").agents[0] for f in ("true", "false")
    )
    assert len(fast.episode_returns) > 20 and max(fast.episode_returns) == 20  # truncated episodes
    np.testing.assert_allclose(fast.episode_returns, plain.episode_returns)
    weights = [load_checkpoint(a.checkpoint)["online"] for a in (fast, plain)]
    for name, tensor in weights[0].items():
        torch.testing.assert_close(tensor, weights[1][name], rtol=1e-5, atol=1e-5)


def test_a_job_stopped_mid_rollout_and_resumed_equals_the_uninterrupted_job(tmp_path):
    from test_refill import _finish, _same_outputs, _train, _wait_for_glob  # real processes and signals

    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    # checkpoints every 200 env steps: mid-rollout (a rollout is 64), the stop lands where it lands
    args = [
        *PQN,
        "budget.env_steps=3200",
        "num_seeds=2",
        "checkpoint.every_env_steps=200",
        "logging.progress=false",
        f"tracking_uri={uri}",
    ]
    _finish(_train([*args, f"output_dir={tmp_path / 'A'}", "study=A"], tmp_path))
    b = _train([*args, f"output_dir={tmp_path / 'B'}", "study=B"], tmp_path)
    _wait_for_glob(tmp_path / "B", "checkpoint.json", b)
    b.send_signal(signal.SIGTERM)
    _finish(b, expect=128 + signal.SIGTERM)
    stopped = torch.load(tmp_path / "B" / "checkpoint.pt", weights_only=True)
    assert 0 < stopped["env_step"] < 3200
    _finish(_train([*args, f"resume={tmp_path / 'B' / 'checkpoint.pt'}"], tmp_path))
    _same_outputs(tmp_path / "A", tmp_path / "B", (0, 1))


def test_a_checkpoint_inside_a_rollout_keeps_the_rollout_so_far(train):
    result = train([*PQN, "budget.env_steps=200", "checkpoint.every_env_steps=100"], study="pqn-mid")
    saved = load_checkpoint(result.output_dir / "checkpoint.pt")
    # the last population checkpoint, at 100 env steps = 25 iterations of 4 envs: one rollout of 16
    # steps learned, nine steps of the second held
    assert saved["env_step"] == 100 and saved["replay"]["pos"] == 9
    assert saved["replay"]["reward"][0, :9].abs().sum() > 0  # the steps so far are kept, not zeros
    assert saved["replay"]["obs"].shape == (1, 16, 4, 4)


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (["learner=pqn"], "learns over rollouts, not from UniformReplay: choose replay=rollout"),
        (["replay=rollout"], "which learner DQNLearner does not learn from: choose learner=pqn"),
        ([*PQN, "agent.batch_size=32", "agent.train_every=4"], "agent.batch_size=32, agent.train_every=4"),
        ([*PQN, "num_seeds=3", "population_size=2"], "cannot hand a row to a new agent mid-rollout"),
        ([*PQN, "replay.num_minibatches=3"], r"num_minibatches \(3\) must divide .* \(16 x 4\)"),
        ([*PQN, "learner.q_lambda=1.5"], r"learner.q_lambda \(1.5\) must be in \[0, 1\]"),
        ([*PQN, "replay.num_steps=0"], r"replay.num_steps \(0\) must be >= 1"),
        ([*PQN, "env=atari_pong"], "frame_stack"),
        ([*PQN, "budget.env_steps=null", "budget.episodes=5"], "anneals over the budget's updates"),
    ],
)
def test_what_does_not_fit_a_rollout_is_refused_by_name(tmp_path, overrides, message):
    if "env=atari_pong" in overrides:
        pytest.importorskip("ale_py")
    cfg = compose_config([*overrides, f"output_dir={tmp_path / 'out'}", "logging.mlflow=false"])
    with pytest.raises(ConfigError, match=message):
        run_training(cfg, overrides)
    assert not (tmp_path / "out").exists()  # refused before anything was written


@pytest.mark.slow
def test_the_cartpole_pqn_preset_solves_seeds_and_stops_when_solved(train):
    # The preset on four seeds no search, validation or check used, as one population: each agent stops
    # at its first periodic greedy eval of 500 and its final greedy eval (10 fresh episodes) decides. It
    # solved 20/20 validation seeds here; a CPU with other kernels changes each seed's luck, so one miss
    # in four is allowed, never a collapse (a random policy lasts ~22 steps).
    result = train(["+experiment=cartpole_pqn", "seed=710", "num_seeds=4"])
    evals = [(a.seed, a.final_eval_mean) for a in result.agents]
    solved = [a for a in result.agents if a.final_eval_mean >= 475]
    assert len(solved) >= 3 and min(e for _, e in evals) >= 200, evals
    for agent in solved:  # stopped at a periodic evaluation, long before the 200k budget
        assert agent.summary["env_steps"] < 200_000
        assert agent.summary["time_to_solve_env_steps"] <= agent.summary["env_steps"]


@pytest.mark.slow
def test_the_minatar_pqn_preset_learns_breakout_above_random(train):
    """minatar_pqn (128 envs per agent, rollouts of 32 steps) for ten rollouts, 41k frames, epsilon over
    the first 20k: both seeds' greedy returns are several times a uniform random policy's (~0.4)."""
    pytest.importorskip("minatar")
    from test_atari_minatar import _random_policy_mean, _spec

    random_mean = _random_policy_mean(_spec("minatar_breakout"))
    result = train(
        [
            "+experiment=minatar_pqn",
            "num_seeds=2",
            "budget.env_steps=40960",
            "exploration.decay_steps=20000",
            "eval.episodes=20",
            "eval.envs=20",
            "checkpoint.every_env_steps=null",
        ]
    )
    evals = [a.final_eval_mean for a in result.agents]
    assert 0.2 < random_mean < 0.6
    assert min(evals) > 5 * random_mean, (evals, random_mean)
