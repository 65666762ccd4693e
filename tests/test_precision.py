"""precision=bf16: the learner's matrix products in bfloat16, everything else float32.

What must hold: the hand-written backward computes what autograd computes under the same autocast;
both are the float32 gradient up to bfloat16's rounding (and not the float32 numbers themselves: the
products really ran in bfloat16); weights, gradients and optimiser state stay float32; an agent still
trains bit for bit the same alone and inside a population; the setting is part of the variant and
refused when misspelt. fp32 (the default) is held to the old numbers by the characterisation test.
"""

import numpy as np
import pytest
import torch

from conftest import SMOKE
from dqnrepro.checkpoint import load_checkpoint
from dqnrepro.config import ConfigError
from dqnrepro.fast import backward
from dqnrepro.job import variant_of
from dqnrepro.losses import HuberLoss
from dqnrepro.networks import MLP, flatten_parameters
from dqnrepro.train import run_training

K, B, OBS, A = 3, 64, 6, 4
SHORT = [*SMOKE, "budget.env_steps=600", "eval.episodes=2", "precision=bf16"]


def _grads(dtype: torch.dtype, manual: bool) -> list[torch.Tensor]:
    """d Huber loss / d parameters of a [64, 64] MLP on one fixed minibatch, by hand or by autograd."""
    gens = [torch.Generator().manual_seed(s) for s in range(K)]
    net = MLP((OBS,), A, K, gens, [64, 64])
    flatten_parameters(net)
    data = torch.Generator().manual_seed(7)
    obs = torch.randn(K, B, OBS, generator=data)
    action = torch.randint(0, A, (K, B, 1), generator=data)
    target = torch.randn(K, B, generator=data) * 2
    loss = HuberLoss()
    if manual:
        q, saved = backward.forward_with_activations(net, obs, dtype)
        assert q.dtype == torch.float32  # the loss always sees float32 values
        q_tm1 = q.gather(-1, action).squeeze(-1)
        _, grad = loss.value_and_grad(q_tm1, target)
        grad_q = torch.zeros_like(q).scatter_(-1, action, (grad / B).unsqueeze(-1))
        backward.backward_into_grads(net, saved, grad_q)
        return [p.grad.clone() for p in net.parameters()]
    with torch.autocast("cpu", dtype=dtype, enabled=dtype != torch.float32):
        q = net(obs)
        assert q.dtype == torch.float32
        value = loss(q.gather(-1, action).squeeze(-1), target).mean(-1).sum()
        return list(torch.autograd.grad(value, list(net.parameters())))


def _relative_error(found: torch.Tensor, exact: torch.Tensor) -> float:
    return float((found - exact).norm() / exact.norm())


def test_bf16_gradients_by_hand_equal_autograd_under_autocast_and_round_the_fp32_ones():
    exact = _grads(torch.float32, manual=False)
    by_hand, by_autograd = _grads(torch.bfloat16, manual=True), _grads(torch.bfloat16, manual=False)
    for e, h, a in zip(exact, by_hand, by_autograd, strict=True):
        assert h.dtype == a.dtype == torch.float32
        torch.testing.assert_close(h, a, rtol=1e-3, atol=1e-7)  # the same bfloat16 products and sums
        # bfloat16 keeps 8 significant bits; through three layers the first one's gradient is ~5% off
        assert _relative_error(h, exact=e) < 1e-1
        assert not torch.equal(h, e)  # the products did run in bfloat16
    # fp32 by hand is autograd's float32 gradient (the old path, unchanged)
    for e, h in zip(exact, _grads(torch.float32, manual=True), strict=True):
        torch.testing.assert_close(h, e, rtol=1e-5, atol=1e-7)


@pytest.mark.parametrize(
    "preset",
    [
        ["+experiment=cartpole_corrected"],  # the hand-written backward
        ["+experiment=rainbow_cartpole", "agent.learning_starts=200"],  # autograd: C51, dueling, noisy
    ],
    ids=["dqn-by-hand", "rainbow-autocast"],
)
def test_bf16_agent_trains_the_same_alone_as_inside_a_population(train, preset):
    population = train([*preset, *SHORT, "num_seeds=3", "seed=40"], study="bf16-pop")
    alone = train([*preset, *SHORT, "num_seeds=1", "seed=41"], study="bf16-alone")
    np.testing.assert_array_equal(population.agents[1].episode_returns, alone.agents[0].episode_returns)
    saved = [load_checkpoint(r.agents[k].checkpoint) for r, k in ((population, 1), (alone, 0))]
    for name, tensor in saved[0]["online"].items():
        assert tensor.dtype == torch.float32, name  # master weights stay float32
        assert torch.equal(tensor, saved[1]["online"][name]), name


def test_bf16_learns_differently_from_fp32_and_is_part_of_the_variant(train):
    fp32 = train(
        ["+experiment=cartpole_corrected", *SMOKE, "budget.env_steps=600", "eval.episodes=2", "seed=5"]
    )
    bf16 = train(["+experiment=cartpole_corrected", *SHORT, "seed=5"])
    weights = [load_checkpoint(r.agents[0].checkpoint)["online"] for r in (fp32, bf16)]
    assert any(not torch.equal(weights[0][n], weights[1][n]) for n in weights[0])
    assert "precision=bf16" in bf16.variant and "precision" not in fp32.variant
    assert variant_of(["precision=bf16", "seed=3"]) == "precision=bf16"


@pytest.mark.parametrize("value", ["fp16", "float32", "BF16"])
def test_an_unknown_precision_is_refused_before_anything_is_written(tmp_path, value):
    from conftest import compose_config

    overrides = [f"precision={value}", "logging.mlflow=false", f"output_dir={tmp_path / 'out'}"]
    with pytest.raises(ConfigError, match=rf"precision \('{value}'\) must be one of fp32, bf16"):
        run_training(compose_config(overrides), overrides)
    assert not (tmp_path / "out").exists()
