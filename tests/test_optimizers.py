"""dqnrepro.fast.optimizers against torch.optim: the same numbers bit for bit, the same checkpoint format."""

from __future__ import annotations

import subprocess
import sys

import pytest
import torch
from torch.optim.lr_scheduler import LinearLR

from dqnrepro.fast import optimizers

# 40 steps (20 in the checkpoint test) with beta2 >= 0.9: rho_t <= 5 for the first steps (the unrectified
# update) and > 5 after (the rectified one), so both of RAdam's branches run
RADAM_CASES = [
    ("RAdam", dict()),  # torch's defaults (foreach=None: the for-loop path on the CPU)
    ("RAdam", dict(lr=2.5e-4, eps=1e-8, weight_decay=0, foreach=True)),  # conf/optimizer/radam.yaml's
    ("RAdam", dict(lr=1e-3, weight_decay=0.1, foreach=True)),  # coupled weight decay
    ("RAdam", dict(lr=1e-3, weight_decay=0.1, foreach=False, maximize=True)),
    ("RAdam", dict(lr=1e-3, weight_decay=0.01, decoupled_weight_decay=True, foreach=True)),
    ("RAdam", dict(lr=1e-3, betas=(0.8, 0.9), weight_decay=0.05, decoupled_weight_decay=True, foreach=False)),
]
CASES = [
    ("Adam", dict(lr=1e-3, fused=True)),
    ("Adam", dict(lr=1e-3, eps=1e-4, amsgrad=True, fused=True)),
    ("Adam", dict(lr=1e-3, weight_decay=0.1, foreach=True)),
    ("AdamW", dict(lr=1e-4, weight_decay=0.01, amsgrad=True, fused=True)),  # the seed paper's
    ("AdamW", dict(lr=1e-3, betas=(0.8, 0.9), fused=False, foreach=False)),
    ("RMSprop", dict(lr=2.5e-4, alpha=0.95, eps=0.01, centered=True, foreach=True)),  # Nature's
    ("RMSprop", dict(lr=1e-3, alpha=0.9, eps=1e-6, weight_decay=0.01)),
    ("RMSprop", dict(lr=1e-3, momentum=0.9, centered=True, maximize=True)),
    *RADAM_CASES,
]


def _run(optimizer_class, settings, param, grads, schedule=True):
    optimizer = optimizer_class([param], **settings)
    lr_schedule = (
        LinearLR(optimizer, start_factor=1.0, end_factor=0.1, total_iters=len(grads)) if schedule else None
    )
    for grad in grads:
        param.grad = grad.clone()
        optimizer.step()
        if lr_schedule is not None:
            lr_schedule.step()
    return optimizer


@pytest.mark.parametrize(("name", "settings"), CASES)
def test_each_step_equals_torch_optims_bit_for_bit(name, settings):
    gen = torch.Generator().manual_seed(0)
    start = torch.randn(3, 257, generator=gen)
    # gradients of very different scales, some exactly zero, as a DQN update's are
    grads = [
        torch.randn(3, 257, generator=gen) * 10.0 ** (i % 5 - 3) * (torch.rand(3, 257, generator=gen) > 0.1)
        for i in range(40)
    ]
    ours, theirs = start.clone().requires_grad_(), start.clone().requires_grad_()
    mine = _run(getattr(optimizers, name), settings, ours, grads)
    torchs = _run(getattr(torch.optim, name), settings, theirs, grads)
    assert not torch.equal(ours, start)  # it moved
    assert torch.equal(ours, theirs)
    state, expected = mine.state_dict(), torchs.state_dict()
    assert sorted(state["state"][0]) == sorted(expected["state"][0])
    for key, value in expected["state"][0].items():
        assert torch.equal(state["state"][0][key], value), key
        assert state["state"][0][key].dtype == value.dtype and state["state"][0][key].device == value.device
    assert state["param_groups"] == expected["param_groups"]


def _radam_rho(step, beta2):
    rho_inf = 2 / (1 - beta2) - 1
    return rho_inf - 2 * step * beta2**step / (1 - beta2**step)


@pytest.mark.parametrize("beta2", sorted({s.get("betas", (0.9, 0.999))[1] for _, s in RADAM_CASES}))
def test_the_radam_cases_run_both_of_its_branches(beta2):
    assert _radam_rho(1, beta2) <= 5 < _radam_rho(10, beta2)


@pytest.mark.parametrize(
    ("name", "settings"), [CASES[1], CASES[3], CASES[5], RADAM_CASES[2], RADAM_CASES[4], RADAM_CASES[5]]
)
def test_a_checkpoint_moves_between_torch_optim_and_ours_and_training_goes_on_identically(name, settings):
    gen = torch.Generator().manual_seed(1)
    start = torch.randn(2, 65, generator=gen)
    grads = [torch.randn(2, 65, generator=gen) for _ in range(20)]
    reference = start.clone().requires_grad_()
    _run(getattr(torch.optim, name), settings, reference, grads, schedule=False)
    for first, second in ((torch.optim, optimizers), (optimizers, torch.optim)):
        param = start.clone().requires_grad_()
        before = _run(getattr(first, name), settings, param, grads[:10], schedule=False)
        after = getattr(second, name)([param], **settings)
        after.load_state_dict(before.state_dict())
        for grad in grads[10:]:
            param.grad = grad.clone()
            after.step()
        assert torch.equal(param, reference), (first.__name__, second.__name__)


def test_ours_take_one_tensor_and_refuse_bad_settings():
    with pytest.raises(ValueError, match="exactly one parameter tensor"):
        optimizers.Adam([torch.zeros(2, requires_grad=True), torch.zeros(2, requires_grad=True)])
    with pytest.raises(ValueError, match="lr"):
        optimizers.AdamW([torch.zeros(2, requires_grad=True)], lr=-1.0)
    with pytest.raises(ValueError, match="betas"):
        optimizers.Adam([torch.zeros(2, requires_grad=True)], betas=(0.9, 1.0))
    with pytest.raises(ValueError, match="alpha"):
        optimizers.RMSprop([torch.zeros(2, requires_grad=True)], alpha=-0.5)
    with pytest.raises(ValueError, match="exactly one parameter tensor"):
        optimizers.RAdam([torch.zeros(2, requires_grad=True), torch.zeros(2, requires_grad=True)])
    for bad, match in (
        (dict(lr=-1e-3), "lr"),
        (dict(lr=torch.tensor([1e-3, 1e-3])), "1-element"),
        (dict(eps=-1.0), "eps"),
        (dict(betas=(1.0, 0.999)), "betas"),
        (dict(betas=(0.9, -0.1)), "betas"),
        (dict(weight_decay=-0.01), "weight_decay"),
        (dict(differentiable=True), "differentiable"),
    ):
        with pytest.raises(ValueError, match=match):
            optimizers.RAdam([torch.zeros(2, requires_grad=True)], **bad)
        if "differentiable" not in bad:  # torch's refuses the same (its differentiable needs autograd)
            with pytest.raises(ValueError):
                torch.optim.RAdam([torch.zeros(2, requires_grad=True)], **bad)


@pytest.mark.parametrize(
    ("name", "settings"),
    [
        ("RAdam", dict(lr=1e-3, foreach=True)),
        ("RAdam", dict(lr=1e-3, weight_decay=0.1, foreach=False)),
        ("RAdam", dict(lr=1e-3, weight_decay=0.01, decoupled_weight_decay=True, foreach=True)),
        ("Adam", dict(lr=1e-3, fused=True)),
    ],
)
def test_step_rows_steps_each_row_as_torch_optim_steps_that_row_alone(name, settings):
    """A refilling population's step: some rows only, each with its own step count and lr, equals a
    torch.optim optimiser per row stepped only when its row is."""
    gen = torch.Generator().manual_seed(2)
    rows, width = 4, 256
    start = torch.randn(rows, width, generator=gen)
    ours = start.clone().requires_grad_()
    mine = getattr(optimizers, name)([ours], **settings)
    mine.per_row_steps = True
    alone = [start[r].clone().requires_grad_() for r in range(rows)]
    theirs = [getattr(torch.optim, name)([alone[r]], **settings) for r in range(rows)]
    # all rows at first, then rows that began later, at other lrs; row 3 is never stepped after step 2
    calls = [(None, None)] * 2 + [([0, 2], [1e-3, 5e-4]), ([1], [2e-3]), ([0, 1], [1e-3, 2e-3])] * 6
    for i, (stepped, lrs) in enumerate(calls):
        grad = torch.randn(rows, width, generator=gen) * 10.0 ** (i % 4 - 2)
        ours.grad = grad.clone()
        if stepped is None:
            mine.step()
            stepped, lrs = list(range(rows)), [settings["lr"]] * rows
        else:
            mine.step_rows(stepped, lrs)
        for r, lr in zip(stepped, lrs, strict=True):
            theirs[r].param_groups[0]["lr"] = lr
            alone[r].grad = grad[r].clone()
            theirs[r].step()
    assert not torch.equal(ours, start)
    state = mine.state[ours]
    for r in range(rows):
        assert torch.equal(ours[r], alone[r]), r
        for key, value in theirs[r].state[alone[r]].items():
            assert torch.equal(state[key][r], value), (r, key)
            assert state[key].dtype == value.dtype and state[key].device == value.device, (r, key)
    assert state["step"].tolist() == [14.0, 14.0, 8.0, 2.0]


@pytest.mark.parametrize("foreach", [None, True, False])
def test_radam_never_imports_torch_dynamo(foreach):
    code = (
        "import sys, torch\n"
        "from dqnrepro.fast.optimizers import RAdam\n"
        "p = torch.randn(2, 64, requires_grad=True)\n"
        f"o = RAdam([p], weight_decay=0.01, foreach={foreach})\n"
        "for _ in range(8):\n"
        "    p.grad = torch.randn(2, 64)\n"
        "    o.step()\n"
        "o.per_row_steps = True\n"
        "o.state.clear()\n"
        "o.step_rows([1], [1e-3])\n"
        "print('torch._dynamo' in sys.modules)\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert done.returncode == 0, done.stderr[-3000:]
    assert done.stdout.strip().splitlines()[-1] == "False"


def test_a_training_job_never_imports_torch_dynamo():
    # torch.optim's classes import torch._dynamo on first use (about a second of every job's start)
    code = (
        "import sys, tempfile\n"
        "sys.path.insert(0, 'tests')\n"
        "from conftest import compose_config\n"
        "from dqnrepro.train import run_training\n"
        "d = tempfile.mkdtemp()\n"
        "for preset in ('cartpole_corrected', 'cartpole_paper', 'minatar_dqn'):\n"
        "    o = [f'+experiment={preset}', 'budget.env_steps=120', 'budget.episodes=null',\n"
        "         'agent.learning_starts=100', 'agent.batch_size=8', 'replay.capacity=500',\n"
        "         'eval.episodes=1',\n"
        "         'env.max_episode_steps=50', 'logging.progress=false', f'tracking_uri=sqlite:///{d}/m.db',\n"
        "         f'output_dir={d}/{preset}']\n"
        "    run_training(compose_config(o), o)\n"
        "print('torch._dynamo' in sys.modules)\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert done.returncode == 0, done.stderr[-3000:]
    assert done.stdout.strip().splitlines()[-1] == "False"
