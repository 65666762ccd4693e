"""Distributional learners (C51, QR-DQN, IQN) and noisy networks: their formulas on hand-worked numbers, the
population's guarantees (independent agents, an agent's numbers independent of K, exact resume) for
each, and short real trainings."""

from __future__ import annotations

import functools
import json
import re
import shutil

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from conftest import SMALL_DISTRIBUTIONAL, SMOKE, compose_config, options
from dqnrepro.build import learner_network_settings
from dqnrepro.checkpoint import load_checkpoint
from dqnrepro.config import apply_command_line_choices, build, option_file, resolve_target, validate
from dqnrepro.learners import UpdateStats
from dqnrepro.learners.dqn import DQNLearner
from dqnrepro.losses import categorical_projection, quantile_huber_loss, quantile_midpoints
from dqnrepro.networks import (
    MLP,
    StackedLinear,
    StackedNoisyLinear,
    clear_noise,
    quantile_values,
    sample_noise,
)
from dqnrepro.registry import register, registered_name
from dqnrepro.replay import Batch
from dqnrepro.rollout import RolloutStore
from dqnrepro.seeding import torch_generators
from dqnrepro.train import run_training

SUPPORT = torch.tensor([-1.0, 0.0, 1.0])  # v_min -1, v_max 1, delta_z 1


@pytest.mark.parametrize(
    "probs,reward,discount,expected",
    [
        ([0.0, 1.0, 0.0], 0.5, 1.0, [0.0, 0.5, 0.5]),  # 0 -> 0.5: half to atom 0, half to atom 1
        ([0.0, 0.0, 1.0], 1.0, 0.9, [0.0, 0.0, 1.0]),  # 1.9 spills past v_max: all on v_max
        ([1.0, 0.0, 0.0], -3.0, 0.5, [1.0, 0.0, 0.0]),  # -3.5 spills past v_min: all on v_min
        ([0.2, 0.3, 0.5], -0.25, 0.0, [0.25, 0.75, 0.0]),  # terminal: all the mass at r = -0.25
        ([0.5, 0.0, 0.5], 0.0, 0.25, [0.125, 0.75, 0.125]),  # gamma^n = 0.5^2: atoms at -0.25 and 0.25
        ([0.0, 1.0, 0.0], 1.0, 1.0, [0.0, 0.0, 1.0]),  # lands exactly on an atom (l = u): all of it there
    ],
)
def test_categorical_projection_on_hand_worked_rows(probs, reward, discount, expected):
    projected = categorical_projection(
        SUPPORT, torch.tensor([probs]), torch.tensor([reward]), torch.tensor([discount])
    )
    torch.testing.assert_close(projected, torch.tensor([expected]))
    assert projected.sum().item() == pytest.approx(1.0)


def test_categorical_projection_keeps_leading_axes_and_checks_shapes():
    probs = torch.full((2, 3, 3), 1 / 3)  # [K, B, N]
    out = categorical_projection(SUPPORT, probs, torch.zeros(2, 3), torch.ones(2, 3))
    torch.testing.assert_close(out, probs)  # r = 0, discount 1: the same distribution
    with pytest.raises(ValueError, match="shape mismatch"):
        categorical_projection(SUPPORT, probs, torch.zeros(3), torch.ones(3))


@pytest.mark.parametrize(
    "quantiles,taus,target,kappa,loss,grad",
    [
        # u = 0.5 - theta: 0.5 and -0.5, Huber 0.125 each, weights |0.25 - 0| and |0.75 - 1|
        ([0.0, 1.0], [0.25, 0.75], [0.5], 1.0, 0.0625, [-0.125, 0.125]),
        ([0.0], [0.5], [3.0], 1.0, 1.25, [-0.5]),  # |u| = 3 > kappa: kappa (|u| - kappa / 2) = 2.5, x 0.5
        ([0.0], [0.5], [3.0], 2.0, 1.0, [-0.5]),  # kappa 2: 2 (3 - 1) / 2 = 2, x 0.5
        ([0.0], [0.5], [3.0], 0.0, 1.5, [-0.5]),  # kappa 0: plain quantile loss 0.5 |u|
        ([0.0], [0.25], [-1.0, 1.0], 1.0, 0.25, [0.25]),  # mean over targets: (0.75 0.5 + 0.25 0.5) / 2
    ],
)
def test_quantile_huber_loss_and_gradient_on_hand_worked_pairs(quantiles, taus, target, kappa, loss, grad):
    theta = torch.tensor([quantiles], requires_grad=True)
    value = quantile_huber_loss(theta, torch.tensor([target]), torch.tensor(taus), kappa)
    assert value.item() == pytest.approx(loss)
    value.sum().backward()
    torch.testing.assert_close(theta.grad, torch.tensor([grad]))


def test_quantile_midpoints_are_qr_dqns_fractions():
    torch.testing.assert_close(quantile_midpoints(4), torch.tensor([0.125, 0.375, 0.625, 0.875]))


# --- IQN's tau embedding
def test_iqn_embedding_is_features_times_relu_of_cosines_on_hand_worked_taus():
    net = MLP((3,), 2, 1, torch_generators([0], "network"), [2], tau_embedding_dim=2)
    with torch.no_grad():  # phi(tau) = ReLU(I [cos(0), cos(pi tau)]) = [1, max(cos(pi tau), 0)]
        net.tau_embedding.weight.copy_(torch.eye(2).unsqueeze(0))
        net.tau_embedding.bias.zero_()
    obs = torch.randn(1, 4, 3)
    features = net.features(obs)  # [1, 4, 2]
    out = quantile_values(net, obs, torch.tensor([0.0, 0.5, 1.0]).expand(1, 4, 3))
    assert out.shape == (1, 4, 2, 3)  # [K, B, actions, taus]
    by_tau = [features, features * torch.tensor([1.0, 0.0]), features * torch.tensor([1.0, 0.0])]
    for t, scaled in enumerate(by_tau):  # cos(pi / 2) = 0 and ReLU(cos(pi)) = ReLU(-1) = 0
        torch.testing.assert_close(out[..., t], net.head_forward(scaled), atol=1e-6, rtol=0)


def test_iqn_each_agents_taus_come_from_its_own_stream():
    three, one = _learner_of(LEARNERS["iqn"], [0, 1, 2]), _learner_of(LEARNERS["iqn"], [1])
    taus3, taus1 = three.sample_taus(4, 8), one.sample_taus(4, 8)
    assert taus3.shape == (3, 4, 8) and torch.all((taus3 >= 0) & (taus3 < 1))
    torch.testing.assert_close(taus3[1:2], taus1, rtol=0, atol=0)
    obs = torch.randn(3, 2, 4)
    assert torch.equal(three.greedy_actions(obs), three.greedy_actions(obs))  # evaluation draws nothing
    state = three.streams["tau_rng"][0].get_state()
    three.greedy_actions(obs)
    assert torch.equal(three.streams["tau_rng"][0].get_state(), state)


# --- noisy layers
def _noisy(num_agents: int, seeds: list[int]) -> StackedNoisyLinear:
    layer = StackedNoisyLinear(num_agents, 3, 2, sigma0=0.5)
    layer.reset_parameters(torch_generators(seeds, "network"))
    return layer


def test_noisy_layer_shapes_init_and_zero_noise_is_the_mean_layer():
    layer = _noisy(2, [0, 1])
    assert layer.weight.shape == layer.weight_sigma.shape == (2, 3, 2) and layer.noise_size == 5
    assert torch.all(layer.weight_sigma == 0.5 / 3**0.5) and torch.all(layer.bias.abs() <= 3**-0.5)
    x = torch.randn(2, 16, 3)
    mean_layer = StackedLinear(2, 3, 2)
    mean_layer.weight.data, mean_layer.bias.data = layer.weight.data, layer.bias.data
    layer.set_noise(torch.zeros(2, 5))  # eps = 0: f(0) = 0
    torch.testing.assert_close(layer(x), mean_layer(x))
    layer.set_noise(None)
    torch.testing.assert_close(layer(x), mean_layer(x))


@pytest.mark.parametrize("rows", [1, 16])  # the two ways the layer computes: acting and a minibatch
def test_noisy_layer_is_mu_plus_sigma_times_factorised_noise(rows):
    layer = _noisy(1, [0])
    eps = torch.randn(1, 5, generator=torch.Generator().manual_seed(3))
    layer.set_noise(eps)
    f = eps.sign() * eps.abs().sqrt()
    weight = layer.weight + layer.weight_sigma * (f[:, :3, None] * f[:, None, 3:])
    bias = layer.bias + layer.bias_sigma * f[:, None, 3:]
    x = torch.randn(1, rows, 3)
    torch.testing.assert_close(layer(x), torch.baddbmm(bias, x, weight))


def test_resampled_noise_changes_outputs_and_an_agents_noise_does_not_depend_on_k():
    net3 = MLP((4,), 2, 3, torch_generators([0, 1, 2], "network"), [8], noisy=True)
    net1 = MLP((4,), 2, 1, torch_generators([1], "network"), [8], noisy=True)
    obs = torch.randn(1, 5, 4)
    sample_noise(net3, torch_generators([0, 1, 2], "noise"))
    sample_noise(net1, torch_generators([1], "noise"))
    first = net3(obs.expand(3, 5, 4))
    torch.testing.assert_close(first[1:2], net1(obs), rtol=0, atol=0)  # agent 1 alone = agent 1 of three
    sample_noise(net3, torch_generators([5, 6, 7], "noise"))
    assert not torch.equal(net3(obs.expand(3, 5, 4)), first)
    clear_noise(net3)
    clear_noise(net1)
    torch.testing.assert_close(net3(obs.expand(3, 5, 4))[1:2], net1(obs), rtol=0, atol=0)


# --- every learner: independent agents, real trainings
def _learner_cases() -> dict[str, list[str]]:
    """One case per learner class, found from the learner group's options (the project's and the
    installed plugins': a new learner joins with no edit here), small where ``SMALL_DISTRIBUTIONAL``
    says how, on the first CartPole preset that picks it (PQN's) or ``cartpole_corrected``; plus a
    noisy network and Rainbow."""
    small = {overrides[0].split("=")[1]: overrides for overrides in SMALL_DISTRIBUTIONAL.values()}
    cases: dict[str, list[str]] = {}
    classes: set[str] = set()
    for option in sorted(options("learner"), key=lambda o: (o not in small, o)):
        target = OmegaConf.load(option_file("learner", option))["_target_"]
        if target in classes:
            continue
        classes.add(target)
        pickers = [
            preset
            for preset in options("experiment")
            if preset.startswith("cartpole")
            and re.search(rf"/learner:\s*{option}\b", option_file("experiment", preset).read_text())
        ]
        cases[option] = [
            f"+experiment={(pickers or ['cartpole_corrected'])[0]}",
            *small.get(option, [f"learner={option}"]),
        ]
    cases["noisy_dqn"] = ["+experiment=cartpole_corrected", "network.noisy=true", "exploration=none"]
    cases["rainbow"] = [
        "+experiment=rainbow_cartpole",
        "network.hidden_sizes=[32,32]",
        "replay.capacity=2000",
    ]
    return cases


@register("learner")
class MaskedDQNLearner(DQNLearner):
    """A learner with a per-agent random stream of its own, written as a researcher would, with no line
    of the base class, the build or the config's runtime arguments naming it: each update weights
    every transition by a Bernoulli(1/2) mask (Osband et al. 2016's bootstrap masks, one per agent),
    drawn from the agent's own stream ``bootstrap_masks``."""

    RANDOM_STREAMS = {"mask_rng": "bootstrap_masks"}

    def compute_grads(self, batch: Batch) -> UpdateStats:
        shape = batch.reward.shape[1:]
        masks = torch.stack(
            [torch.bernoulli(torch.full(shape, 0.5), generator=g) for g in self.streams["mask_rng"]]
        )
        target = self.td_target(batch)
        q_tm1 = self.online(batch.obs).gather(-1, batch.action.unsqueeze(-1)).squeeze(-1)
        loss = (self.loss(q_tm1, target) * masks).mean(dim=-1)
        self.apply_gradient(loss)
        return UpdateStats(loss.detach(), q_tm1.detach().mean(dim=-1))


LEARNERS = _learner_cases()
LEARNERS["own_stream"] = [
    "+experiment=cartpole_corrected",
    f"learner._target_={registered_name(MaskedDQNLearner)}",
]


def test_the_learner_cases_cover_every_learner_class_a_plugins_too():
    assert {"dqn", "c51_cartpole", "qr", "iqn", "pqn", "munchausen"} <= set(LEARNERS)


def test_a_learners_own_stream_is_each_agents_and_travels_with_it():
    learner = _learner_of(LEARNERS["own_stream"], [0, 1, 2])
    made = torch_generators([0, 1, 2], "bootstrap_masks")
    assert [g.get_state().tolist() for g in learner.streams["mask_rng"]] == [
        g.get_state().tolist() for g in made
    ]
    assert len({tuple(g.get_state().tolist()) for g in made}) == 3  # each agent's stream is its own
    assert made[0].initial_seed() not in {
        g.initial_seed() for g in torch_generators([0], "taus") + torch_generators([0], "noise")
    }
    learner.update(_batch(3))
    assert all(
        g.get_state().tolist() != m.get_state().tolist()
        for g, m in zip(learner.streams["mask_rng"], made, strict=True)
    )
    after = [g.get_state() for g in learner.streams["mask_rng"]]
    learner.keep_agents([2, 0])
    assert [g.get_state().tolist() for g in learner.streams["mask_rng"]] == [
        after[2].tolist(),
        after[0].tolist(),
    ]
    assert len(learner.state_dict()["mask_rng"]) == 2


def _learner_of(overrides: list[str], seeds: list[int]):
    cfg = compose_config(overrides)
    cfg = apply_command_line_choices(cfg, overrides)
    validate(cfg)
    network = build(
        cfg,
        "network",
        obs_shape=(4,),
        n_actions=2,
        num_agents=len(seeds),
        init_generators=torch_generators(seeds, "network"),
        **learner_network_settings(cfg),
    )
    return build(
        cfg,
        "learner",
        network=network,
        make_optimizer=build(cfg, "optimizer"),
        loss=build(cfg, "loss"),
        gamma=0.99,
        double_dqn=True,
        agent_streams=functools.partial(torch_generators, seeds),
    )


def _batch(k: int, b: int = 8) -> Batch:
    gen = torch.Generator().manual_seed(0)
    obs = torch.randn(k, b, 4, generator=gen)
    return Batch(
        obs,
        torch.randint(0, 2, (k, b), generator=gen),
        torch.randn(k, b, generator=gen),
        torch.randn(k, b, 4, generator=gen),
        torch.zeros(k, b, dtype=torch.bool),
        torch.zeros(k, b, dtype=torch.bool),
        target=torch.randn(
            k, b, generator=gen
        ),  # a rollout's regression targets (PQN's), unread by the others
    )


@pytest.mark.parametrize("name", LEARNERS)
def test_a_gradient_reaches_only_its_own_agent(name):
    learner = _learner_of(LEARNERS[name], [0, 1, 2])
    batch = _batch(3)
    poisoned = batch._replace(reward=batch.reward.clone(), target=batch.target.clone())
    poisoned.reward[1] += 50.0  # only agent 1's data changes
    poisoned.target[1] += 50.0
    grads = []
    for b in (batch, poisoned):
        for streams in learner.random_streams().values():  # the same noise and taus for both
            for gen, seed in zip(streams, [0, 1, 2], strict=True):
                gen.manual_seed(seed)
        if learner.noisy:
            learner.sample_update_noise()
        learner.compute_grads(b)
        grads.append(learner.flat_online.grad.clone())
    assert torch.equal(grads[0][0], grads[1][0]) and torch.equal(grads[0][2], grads[1][2])
    assert not torch.equal(grads[0][1], grads[1][1])
    stats = learner.update(batch)
    assert stats.loss.shape == stats.q_mean.shape == (3,) and torch.isfinite(stats.loss).all()
    assert learner.greedy_actions(torch.zeros(3, 5, 4)).shape == (3, 5)


@pytest.mark.parametrize("name", ["iqn", "rainbow"])
def test_dropped_agents_take_their_random_streams_with_them(name):
    learner = _learner_of(LEARNERS[name], [0, 1, 2])
    before = {key: [g.get_state() for g in gens] for key, gens in learner.random_streams().items()}
    assert before  # iqn: its taus; rainbow: its noise
    learner.keep_agents([2, 0])
    for key, gens in learner.random_streams().items():
        assert [g.get_state().tolist() for g in gens] == [before[key][2].tolist(), before[key][0].tolist()]
    assert learner.update(_batch(2)).loss.shape == (2,)
    assert len(learner.state_dict()[next(iter(before))]) == 2


SHORT = ["budget.env_steps=600", "checkpoint.every_env_steps=400", "eval.episodes=2", "logging.mlflow=false"]


def _train(tmp_path, name: str, folder: str, *extra: str):
    case = LEARNERS[name]
    replay = resolve_target("replay._target_", compose_config(case).replay._target_, "replay")
    smoke = [o for o in SMOKE if not o.startswith("agent.")] if issubclass(replay, RolloutStore) else SMOKE
    overrides = [
        *case,
        *smoke,
        *SHORT,
        "logging.progress=false",
        f"output_dir={tmp_path / folder}",
        *extra,
    ]
    return run_training(compose_config(overrides), overrides)


def _weights(result, k: int) -> dict:
    return load_checkpoint(result.agents[k].checkpoint)["online"]


@pytest.mark.parametrize("name", LEARNERS)
def test_each_learner_trains_alone_as_in_a_population_and_resumes_exactly(name, tmp_path):
    population = _train(tmp_path, name, "pop", "num_seeds=2", "seed=40")
    alone = _train(tmp_path, name, "alone", "num_seeds=1", "seed=41")
    np.testing.assert_array_equal(population.agents[1].episode_returns, alone.agents[0].episode_returns)
    assert population.agents[1].final_eval_mean == alone.agents[0].final_eval_mean
    for key, tensor in _weights(alone, 0).items():
        assert torch.equal(tensor, _weights(population, 1)[key]), key

    # the checkpoint of env step 400, as if the job had been stopped there: resumed, it ends the same
    stopped = tmp_path / "stopped"
    shutil.copytree(tmp_path / "alone", stopped)
    meta = stopped / "checkpoint.json"
    meta.write_text(json.dumps({**json.loads(meta.read_text()), "finished": False}))
    shutil.rmtree(stopped / "seed41")
    resumed = _train(
        tmp_path, name, "unused", "num_seeds=1", "seed=41", f"resume={stopped / 'checkpoint.pt'}"
    )
    assert resumed.output_dir == stopped and not (tmp_path / "unused").exists()  # continued, not afresh
    np.testing.assert_array_equal(resumed.agents[0].episode_returns, alone.agents[0].episode_returns)
    for key, tensor in _weights(alone, 0).items():
        assert torch.equal(tensor, _weights(resumed, 0)[key]), key
