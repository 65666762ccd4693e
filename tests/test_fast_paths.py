"""The fast paths (src/dqnrepro/fast/) against the plain torch / MLflow paths they replace, and the one
switch that turns them off (``fast_paths=false``): where a fast path is bit-identical (the flat
optimisers) a whole training is too; the hand-written backward's own test is in tests/test_agent.py."""

from __future__ import annotations

import functools

import numpy as np
import pytest
import torch

from conftest import SMALL_DISTRIBUTIONAL, SMOKE
from dqnrepro import fast
from dqnrepro.checkpoint import load_checkpoint
from dqnrepro.fast import optimizers, tracker_process


def _final_weights(result) -> list[torch.Tensor]:
    return [load_checkpoint(a.checkpoint)["online"] for a in result.agents]


def test_without_the_fast_paths_a_job_trains_bit_identically_where_they_are_exact(train):
    # C51 has no hand-written backward: the only fast path it takes is the flat optimiser
    args = [
        "+experiment=cartpole_corrected",
        *SMALL_DISTRIBUTIONAL["c51"],
        *SMOKE,
        "num_seeds=2",
        "logging.mlflow=false",
    ]
    with_fast, plain = train(args, study="fast-on"), train([*args, "fast_paths=false"], study="fast-off")
    for a, b in zip(with_fast.agents, plain.agents, strict=True):
        assert np.array_equal(a.episode_returns, b.episode_returns)
    for a, b in zip(_final_weights(with_fast), _final_weights(plain), strict=True):
        assert all(torch.equal(a[k], b[k]) for k in a)


def test_without_the_fast_paths_dqn_learns_through_autograd_and_torch_optim(train):
    args = ["+experiment=cartpole_corrected", *SMOKE, "logging.mlflow=false"]
    with_fast, plain = (
        train(args, study="dqn-fast-on"),
        train([*args, "fast_paths=false"], study="dqn-fast-off"),
    )
    a, b = with_fast.agents[0], plain.agents[0]
    # the episodes that ended before learning started (SMOKE: at env step 64) are the same
    before_learning = int(np.searchsorted(np.cumsum(a.episode_returns), 64, side="right"))
    assert before_learning >= 1
    assert np.array_equal(a.episode_returns[:before_learning], b.episode_returns[:before_learning])
    assert a.summary["updates"] == b.summary["updates"] > 0
    for weights in (_final_weights(with_fast)[0], _final_weights(plain)[0]):
        assert all(torch.isfinite(w).all() for w in weights.values())


def test_the_switch_is_read_from_the_command_line_before_hydra_composes():
    assert fast.off_in(["+experiment=cartpole_corrected", "fast_paths=false"])
    assert fast.off_in(["fast_paths=False"]) and fast.off_in(["+fast_paths=0"])
    assert not fast.off_in(["+experiment=cartpole_corrected", "fast_paths=true"]) and not fast.off_in([])
    # without the fast paths a job's MLflow client runs in its own process only when asked to
    assert not tracker_process.should_use("auto", fast_paths=False)
    assert tracker_process.should_use("separate", fast_paths=False)


@pytest.mark.parametrize("name", ["Adam", "AdamW", "RMSprop"])
def test_the_plain_optimizer_is_torch_optims_own_with_the_same_settings(name):
    make = optimizers.plain_optimizer(functools.partial(getattr(optimizers, name), lr=3e-4, eps=1e-6))
    built = make([torch.zeros(2, 3, requires_grad=True)])
    assert type(built) is getattr(torch.optim, name)
    assert built.defaults["lr"] == 3e-4 and built.defaults["eps"] == 1e-6
