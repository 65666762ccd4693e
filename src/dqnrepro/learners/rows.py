"""The population machinery every learner inherits, so that a learner's own module holds its algorithm
and nothing else: K agents as the rows of one flat weight tensor, stepped by one optimiser, each row with
its own lr schedule, update count and random streams, rows kept, dropped, refilled and checkpointed.

Interface (``PopulationRows``, the base of ``learners.PopulationLearner``):
- ``flat_online`` / ``flat_target`` ``[K, N]``: every agent's weights (the networks' parameters are views);
- ``update(batch, rows=None)``: fresh noise, the learner's ``compute_grads`` (autocast for bf16), per-agent
  clipping and one optimiser step of every row, or of ``rows`` only;
- ``streams``: the per-agent random streams the learner declared (``RANDOM_STREAMS``, plus a noisy
  network's noise), one ``torch.Generator`` per row each, made by ``agent_streams(name)`` (the build
  passes ``seeding.torch_generators`` over the agents' root seeds) and carried through ``keep_agents``,
  ``reset_row``, ``state_dict`` and the rows that sit out an update;
- ``enable_agent_clocks`` / ``reset_row``: a refilling population's rows, each on its own clock;
- ``keep_agents``, ``state_dict`` / ``load_state_dict``, ``agent_state(row)``, ``finite_rows``.

Independence is exact: each agent's loss is the mean over its own minibatch, the K losses are summed
(so d loss / d theta_k involves agent k alone), gradients are clipped per agent, and the optimiser is
element-wise over the stacked parameters, i.e. K independent optimisers.
"""

from __future__ import annotations

import contextlib
import copy
from collections import OrderedDict, defaultdict
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar, cast

import numpy as np
import torch
from torch import nn

from dqnrepro.fast.optimizers import FlatOptimizer
from dqnrepro.networks import flatten_parameters, noisy_layers, sample_noise, select_agents_
from dqnrepro.replay import Batch

LRSchedule = torch.optim.lr_scheduler.LRScheduler
COMPUTE_DTYPES = {"fp32": torch.float32, "bf16": torch.bfloat16}  # the `precision` key's options
MakeOptimizer = Callable[[list[nn.Parameter]], torch.optim.Optimizer]
MakeLRSchedule = Callable[[torch.optim.Optimizer], LRSchedule | None]
# a named stream's generators, one per agent of the population (or of one newcomer: a list of one)
AgentStreams = Callable[[str], list[torch.Generator]]
Streams = dict[str, list[torch.Generator]]  # {checkpoint key: one generator per row}
NOISE_STREAM = ("noise_rng", "noise")  # a noisy network's: (its checkpoint key, its seeding stream)


@dataclass
class UpdateStats:
    loss: torch.Tensor  # [K], detached
    q_mean: torch.Tensor  # [K] mean Q(s, a) of the minibatch, detached
    # [K, B] what prioritized replay ranks transitions by (only when it is on): the TD error
    # Q(s, a) - target for expected-value learners, the per-transition loss for distributional ones
    priority: torch.Tensor | None = None
    extra: dict[str, torch.Tensor] = field(default_factory=dict)  # [K] each, logged as train/<name>


def agent_slice(value: Any, agent: int, num_agents: int) -> Any:
    """Agent ``agent``'s part of a (nested) state: tensors with a leading K axis are cut to ``[1, ...]``."""
    if isinstance(value, torch.Tensor):
        whole = value.untyped_storage().nbytes() == value.numel() * value.element_size()
        if num_agents == 1 and whole:  # nothing to cut: no copy (a replay may be most of the memory)
            return value.detach().cpu()
        if value.dim() >= 1 and value.shape[0] == num_agents:
            return value[agent : agent + 1].detach().cpu().clone()
        return value.detach().cpu().clone()
    if isinstance(value, dict):
        return {k: agent_slice(v, agent, num_agents) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return type(value)(agent_slice(v, agent, num_agents) for v in value)
    return value


def clip_grad_norm_per_agent_(params: list[nn.Parameter], max_norm: float) -> torch.Tensor:
    """Scale each agent's gradient (all its tensors together) to norm <= max_norm; returns norms [K]."""
    grads = [p.grad for p in params if p.grad is not None]
    squared = torch.stack([g.pow(2).flatten(1).sum(1) for g in grads]).sum(0)
    norms = squared.sqrt()
    scale = (max_norm / (norms + 1e-6)).clamp(max=1.0)
    for g in grads:
        g.mul_(scale.view(-1, *([1] * (g.dim() - 1))))
    return norms


class RowLR(torch.optim.Optimizer):
    """One row's lr, for one row's own lr schedule (torch's schedulers drive an optimiser's param group):
    a param group without parameters; ``step`` does nothing (the learner's optimiser steps the row)."""

    def __init__(self, defaults: dict[str, Any]) -> None:  # no super().__init__: there are no parameters
        self.defaults = dict(defaults)
        self.param_groups = [{"params": [], **defaults}]
        self.state = defaultdict(dict)
        for hooks in ("_optimizer_step_pre_hooks", "_optimizer_step_post_hooks"):
            setattr(self, hooks, OrderedDict())

    def step(self, closure: Callable[[], float] | None = None) -> None:  # type: ignore[override]
        return None

    @property
    def lr(self) -> float:
        return float(self.param_groups[0]["lr"])


class RowSchedule:
    """A row's lr schedule on its own count of updates (``make_lr_schedule`` over a ``RowLR``)."""

    def __init__(self, make_lr_schedule: MakeLRSchedule, defaults: dict[str, Any]) -> None:
        self.holder = RowLR(defaults)
        self.schedule = make_lr_schedule(self.holder)

    @property
    def lr(self) -> float:
        return self.holder.lr

    def step(self) -> None:
        if self.schedule is not None:
            self.holder.step()  # what torch's scheduler checks was called first
            self.schedule.step()

    def state_dict(self) -> dict | None:
        return self.schedule.state_dict() if self.schedule is not None else None

    def load_state_dict(self, state: dict | None) -> None:
        if self.schedule is not None and state is not None:
            self.schedule.load_state_dict(state)
            self.holder.param_groups[0]["lr"] = self.schedule.get_last_lr()[0]


class PopulationRows:
    """Owns the online and target networks, the optimiser and the random streams of a population.

    Both networks' parameters are moved into one ``[K, N]`` tensor each (``flatten_parameters``), and
    the optimiser is built on that single tensor: one optimiser call per update however many layers.
    """

    # the learner's own per-agent random streams: {checkpoint key: seeding stream name}, e.g. IQN's
    # {"tau_rng": "taus"}; a name seeding does not number gets its own stream all the same
    RANDOM_STREAMS: ClassVar[Mapping[str, str]] = {}

    def __init__(
        self,
        *,
        network: nn.Module,
        make_optimizer: MakeOptimizer,
        make_lr_schedule: MakeLRSchedule,
        grad_clip_value: float | None = None,
        grad_clip_norm: float | None = None,
        agent_streams: AgentStreams | None = None,
        precision: str = "fp32",
    ) -> None:
        self.online = network
        self.target = copy.deepcopy(network).requires_grad_(False)
        self.flat_online = flatten_parameters(self.online)
        self.flat_target = flatten_parameters(self.target)
        self.optimizer = make_optimizer([self.flat_online])
        self.make_lr_schedule = make_lr_schedule
        self.lr_schedule = make_lr_schedule(self.optimizer)
        self.row_schedules: list[RowSchedule] | None = None  # enable_agent_clocks: one per row
        self.grad_clip_value = grad_clip_value
        self.grad_clip_norm = grad_clip_norm
        # precision=bf16: the update's matrix products in bfloat16 (autocast; the hand-written backward
        # casts itself), the weights, gradients, optimiser and losses in float32
        if precision not in COMPUTE_DTYPES:
            raise ValueError(f"precision ({precision!r}) must be one of {', '.join(COMPUTE_DTYPES)}")
        self.compute_dtype = COMPUTE_DTYPES[precision]
        self.params = list(self.online.parameters())  # views of flat_online
        self.grads = self._grad_views()
        self.updates = np.zeros(self.num_agents, dtype=np.int64)  # gradient updates so far, per row
        self.noisy = bool(noisy_layers(self.online))  # each agent's noise from its own stream
        self.streams = self._made_streams(agent_streams, self.num_agents)

    def declared_streams(self) -> dict[str, str]:
        """{checkpoint key: seeding stream} of every per-agent stream: a noisy network's, the learner's."""
        return {**dict([NOISE_STREAM] if self.noisy else []), **self.RANDOM_STREAMS}

    def _made_streams(self, agent_streams: AgentStreams | None, rows: int) -> Streams:
        declared = self.declared_streams()
        if declared and agent_streams is None:
            raise ValueError(f"{type(self).__name__} draws from {', '.join(declared)}: give it agent_streams")
        streams = {key: list(agent_streams(name)) for key, name in declared.items()} if agent_streams else {}
        for key, gens in streams.items():
            if len(gens) != rows:
                raise ValueError(f"{key} needs one generator per agent ({rows}), got {len(gens)}")
        return streams

    def random_streams(self) -> Streams:
        """The per-agent random streams this learner draws from, by their checkpoint key."""
        return self.streams

    @property
    def noise_generators(self) -> list[torch.Generator]:
        return self.streams[NOISE_STREAM[0]]

    @property
    def num_agents(self) -> int:
        return self.flat_online.shape[0]

    @property
    def lr(self) -> float:
        return float(self.optimizer.param_groups[0]["lr"])

    def row_lr(self, row: int) -> float:
        """Row ``row``'s lr now (its own schedule's, with agent clocks)."""
        return self.row_schedules[row].lr if self.row_schedules is not None else self.lr

    @property
    def agent_clocks(self) -> bool:
        return self.row_schedules is not None

    def enable_agent_clocks(self) -> None:
        """From now on each row keeps its own optimiser step count, lr schedule and update count, so a
        row can be handed to an agent that starts later (before the first update: there is no state yet)."""
        if self.optimizer.state or self.updates.any():
            raise RuntimeError("agent clocks are chosen before the first update")
        if not isinstance(self.optimizer, FlatOptimizer):
            raise TypeError(
                f"agent clocks need an optimizer of dqnrepro.fast.optimizers, not {self.optimizer!r}"
            )
        self.optimizer.per_row_steps = True
        defaults = {k: v for k, v in self.optimizer.param_groups[0].items() if k != "params"}
        defaults["lr"] = self.optimizer.defaults["lr"]
        self._row_defaults = defaults
        self.row_schedules = [RowSchedule(self.make_lr_schedule, defaults) for _ in range(self.num_agents)]

    def reset_row(self, row: int, online: torch.Tensor, agent_streams: AgentStreams) -> None:
        """Row ``row`` now holds a new agent: its initial weights ``online`` (one flat row, the target a
        copy), no optimiser state, a fresh lr schedule, no updates, and its own random streams
        (``agent_streams`` over its one seed)."""
        assert self.row_schedules is not None, "reset_row needs enable_agent_clocks"
        with torch.no_grad():
            self.flat_online[row] = online.to(self.flat_online.device)
            self.flat_target[row] = online.to(self.flat_target.device)
        for state in self.optimizer.state.values():
            for value in state.values():
                if isinstance(value, torch.Tensor) and value.dim() >= 1:
                    value[row] = 0
        self.row_schedules[row] = RowSchedule(self.make_lr_schedule, self._row_defaults)
        self.updates[row] = 0
        for key, new in self._made_streams(agent_streams, 1).items():
            self.streams[key][row] = new[0]

    def keep_agents(self, rows: Sequence[int] | np.ndarray | torch.Tensor) -> None:
        """Keep the agents at positions ``rows`` (in that order) and drop the others: networks,
        optimiser state, gradients and random streams. Agents that finished then cost no compute."""
        index = torch.as_tensor(rows).to(self.flat_online.device)
        select_agents_(self.online, self.flat_online, index)
        select_agents_(self.target, self.flat_target, index)
        for state in self.optimizer.state.values():
            for key, value in state.items():
                if isinstance(value, torch.Tensor) and value.dim() >= 1:  # a shared step count has dim 0
                    state[key] = value.index_select(0, index)
        self.grads = self._grad_views()
        for streams in self.streams.values():
            streams[:] = [streams[int(r)] for r in index.tolist()]
        self.updates = self.updates[index.cpu().numpy()]
        if self.row_schedules is not None:
            self.row_schedules = [self.row_schedules[int(r)] for r in index.tolist()]

    def state_dict(self) -> dict:
        """Everything an update depends on, for the population's checkpoint (its live agents' rows)."""
        state = {
            "online": self.flat_online.detach().cpu().clone(),
            "target": self.flat_target.detach().cpu().clone(),
            "optimizer": self.optimizer.state_dict(),
            "lr_schedule": self.lr_schedule.state_dict() if self.lr_schedule is not None else None,
            # one count for the population, as before agent clocks, while the rows agree
            "updates": int(self.updates[0])
            if not self.agent_clocks
            else torch.from_numpy(self.updates.copy()),
        }
        if self.row_schedules is not None:
            state["row_lr_schedules"] = [r.state_dict() for r in self.row_schedules]
        for key, streams in self.streams.items():
            state[key] = [g.get_state() for g in streams]
        return state

    def load_state_dict(self, state: dict) -> None:
        with torch.no_grad():
            self.flat_online.copy_(state["online"])
            self.flat_target.copy_(state["target"])
        self.optimizer.load_state_dict(state["optimizer"])
        if self.lr_schedule is not None and state["lr_schedule"] is not None:
            self.lr_schedule.load_state_dict(state["lr_schedule"])
        saved = state["updates"]
        self.updates = (
            saved.numpy().copy() if isinstance(saved, torch.Tensor) else np.full(self.num_agents, int(saved))
        )
        if self.row_schedules is not None:
            for schedule, saved_schedule in zip(self.row_schedules, state["row_lr_schedules"], strict=True):
                schedule.load_state_dict(saved_schedule)
        for key, streams in self.streams.items():
            if key not in state:
                raise ValueError(f"the checkpoint holds no {key} (the streams of {type(self).__name__})")
            if len(state[key]) != len(streams):
                raise ValueError(f"{key} holds {len(state[key])} streams, not {self.num_agents}")
            for gen, saved in zip(streams, state[key], strict=True):
                gen.set_state(saved)

    def agent_state(self, row: int) -> dict:
        """Row ``row``'s networks and optimiser state, per layer, each tensor cut to ``[1, ...]``."""
        rows = self.num_agents
        optimizer = agent_slice(self.optimizer.state_dict(), row, rows)
        if self.row_schedules is not None:  # the row's own step count and lr, as an agent alone keeps them
            for saved in optimizer["state"].values():
                saved["step"] = saved["step"].reshape(())
            own = self.row_schedules[row].holder.param_groups[0]
            for group in optimizer["param_groups"]:
                group.update({k: own[k] for k in ("lr", "initial_lr") if k in own})
        schedule = self.row_schedules[row] if self.row_schedules is not None else self.lr_schedule
        return {
            "online": agent_slice(self.online.state_dict(), row, rows),
            "target": agent_slice(self.target.state_dict(), row, rows),
            "optimizer": optimizer,
            "lr_schedule": schedule.state_dict() if schedule else None,
        }

    def finite_rows(self) -> list[bool]:
        """Per row: are all of its online weights finite (one host sync)."""
        return torch.isfinite(self.flat_online).all(dim=1).tolist()

    def _grad_views(self) -> list[torch.Tensor]:
        """Each parameter's gradient: a view of flat_online.grad."""
        grads = [p.grad for p in self.params]
        assert all(g is not None for g in grads)
        return cast(list[torch.Tensor], grads)

    def sample_update_noise(self) -> None:
        """Fresh noise for the online and the target network before an update (independent draws)."""
        sample_noise(self.online, self.noise_generators)
        sample_noise(self.target, self.noise_generators)

    def compute_grads(self, batch: Batch) -> UpdateStats:  # the learner's (PopulationLearner)
        raise NotImplementedError

    def update(self, batch: Batch, rows: np.ndarray | None = None) -> UpdateStats:
        """One gradient step of every agent, or only of ``rows`` (with agent clocks): the other rows'
        gradients are computed and thrown away, and their random streams are not drawn from."""
        if rows is None:
            stats = self._gradient(batch)
        else:
            with self._streams_held(rows):
                stats = self._gradient(batch)
        grad = self.flat_online.grad
        assert grad is not None
        if self.grad_clip_value is not None:
            grad.clamp_(-self.grad_clip_value, self.grad_clip_value)
        if self.grad_clip_norm is not None:
            clip_grad_norm_per_agent_([self.flat_online], self.grad_clip_norm)
        if self.row_schedules is None:
            assert rows is None, "a step of some rows only needs enable_agent_clocks"
            self.optimizer.step()
            if self.lr_schedule is not None:
                self.lr_schedule.step()
            self.updates += 1
            return stats
        stepped = list(range(self.num_agents)) if rows is None else rows.tolist()
        assert isinstance(self.optimizer, FlatOptimizer)
        self.optimizer.step_rows(stepped, [self.row_schedules[r].lr for r in stepped])
        for r in stepped:
            self.row_schedules[r].step()
        self.updates[stepped] += 1
        return stats

    def _gradient(self, batch: Batch) -> UpdateStats:
        """Fresh noise (a noisy network), then every row's gradient into ``flat_online.grad``."""
        if self.noisy:
            self.sample_update_noise()
        if self.compute_dtype == torch.float32:
            return self.compute_grads(batch)
        with torch.autocast(self.flat_online.device.type, dtype=self.compute_dtype):
            return self.compute_grads(batch)

    @contextlib.contextmanager
    def _streams_held(self, rows: np.ndarray | None) -> Iterator[None]:
        """While inside, the rows not in ``rows`` draw their noise and fractions from a stand-in stream,
        so their own streams stay where their agents left them."""
        streams = list(self.streams.values())
        if rows is None or not streams:
            yield
            return
        saved = [list(s) for s in streams]
        idle = np.setdiff1d(np.arange(self.num_agents), rows).tolist()
        stand_in = torch.Generator()  # the streams are CPU generators
        for s in streams:
            for r in idle:
                s[r] = stand_in
        try:
            yield
        finally:
            for s, own in zip(streams, saved, strict=True):
                s[:] = own
