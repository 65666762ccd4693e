"""Building a job's components: every config group instantiated (``config.components.build``), runtime
facts (spaces, K, device, each agent's RNG streams) passed as keyword arguments, never read from globals.

``Components`` is everything the loop calls; nothing here writes a file or starts a run, so a job whose
components cannot be built leaves nothing behind.
"""

from __future__ import annotations

import functools
import inspect
from collections.abc import Callable
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf

from dqnrepro.clocks import Updates
from dqnrepro.collectors import Collector
from dqnrepro.config.choices import default_config
from dqnrepro.config.components import build, resolve_target
from dqnrepro.config.schema import TopLevel
from dqnrepro.console import say
from dqnrepro.envs import EnvSpec, env_state
from dqnrepro.errors import ConfigError
from dqnrepro.evaluation import Evaluator
from dqnrepro.exploration import ActionRule
from dqnrepro.fast.optimizers import plain_optimizer
from dqnrepro.learners import AgentStreams, PopulationLearner
from dqnrepro.memory import check_memory, video_bytes
from dqnrepro.networks import flatten_parameters
from dqnrepro.replay import TransitionStore
from dqnrepro.reward_clip import RewardTransform
from dqnrepro.seeding import env_seeds, numpy_generators, torch_generators
from dqnrepro.target_update import TargetUpdate
from dqnrepro.video import as_frame


@dataclass
class Newcomer:
    """What a queued seed starts from when it takes a row: exactly what it would be built with alone."""

    online: torch.Tensor  # its initial weights, one flat row of the learner
    agent_streams: AgentStreams  # the learner's per-agent random streams over its seed
    replay_generator: np.random.Generator  # its replay's sampling stream


@dataclass
class Components:
    """Everything the loop calls, built from the config groups before any run starts."""

    spec: EnvSpec
    envs: gym.vector.VectorEnv
    n_actions: int
    learner: PopulationLearner
    replay: TransitionStore  # a replay memory or a rollout store: its collector reads it
    exploration: ActionRule
    target_update: TargetUpdate
    reward_clip: RewardTransform
    explore_rngs: list[np.random.Generator]
    evaluator: Evaluator
    device: torch.device
    newcomer: Callable[[int], Newcomer]  # seed -> what it starts from in a refilled row
    collector: Collector  # how the replay's data is learned from: when learning phases come, what each holds
    memory_bytes: int = 0  # the job's memory estimate (memory.check_memory)


def _torch_dtype(np_dtype: np.dtype) -> torch.dtype:
    return torch.from_numpy(np.zeros(0, dtype=np_dtype)).dtype


def build_components(
    cfg: DictConfig, settings: TopLevel, seeds: list[int], device: torch.device
) -> Components:
    """Instantiate every group; runtime facts (spaces, K, device, RNG streams) passed as keyword arguments.
    Envs, evaluation envs and exploration streams are one per seed; the learner and the replay hold the
    ``settings.rows`` first seeds' rows (the others take a row when one is free: ``newcomer``)."""
    K, agent, rows = len(seeds), settings.agent, settings.rows
    first = seeds[:rows]
    spec: EnvSpec = build(cfg, "env")
    render_mode = "rgb_array" if settings.eval.video else None  # evaluation envs render for eval.video
    head = learner_network_settings(cfg)  # a distributional learner's atoms, IQN's embedding
    memory = probe_memory(cfg, settings, spec, render_mode, head)
    envs = spec.make_vector(K)
    obs_space, action_space = envs.single_observation_space, envs.single_action_space
    assert isinstance(obs_space, gym.spaces.Box) and isinstance(action_space, gym.spaces.Discrete)
    obs_shape, n_actions = tuple(obs_space.shape), int(action_space.n)

    def make_network(agent_seeds: list[int]) -> torch.nn.Module:
        return build(
            cfg,
            "network",
            obs_shape=obs_shape,
            n_actions=n_actions,
            num_agents=len(agent_seeds),
            init_generators=torch_generators(agent_seeds, "network"),
            **head,
        ).to(device)

    replay = build(
        cfg,
        "replay",
        num_agents=rows,
        obs_shape=obs_shape,
        obs_dtype=_torch_dtype(obs_space.dtype),
        device=device,
        sample_generators=numpy_generators(first, "replay"),
        gamma=agent.gamma,
        frame_stack=spec.frame_stack,
        envs_per_agent=spec.num_envs,
    )
    collector_class = type(replay).collector  # the store's type says what learns from it (collectors.py)
    network = make_network(first)
    make_optimizer = build(cfg, "optimizer")
    if not settings.fast_paths:  # torch.optim's own class for the fast path's bit-identical one
        make_optimizer = plain_optimizer(make_optimizer)
    try:
        learner = build(
            cfg,
            "learner",
            network=network,
            make_optimizer=make_optimizer,
            loss=build(cfg, "loss"),
            make_lr_schedule=build_lr_schedule(cfg, settings, collector_class.schedule(replay, agent)),
            gamma=agent.gamma,
            double_dqn=agent.double_dqn,
            bootstrap_on_truncation=agent.bootstrap_on_truncation,
            grad_clip_value=agent.grad_clip_value,
            grad_clip_norm=agent.grad_clip_norm,
            agent_streams=functools.partial(torch_generators, first),
            precision=settings.precision,
            fast_paths=settings.fast_paths,
        )
    except ConfigError as err:  # the optimiser and its schedule are built inside the learner
        raise ConfigError(f"learner, optimizer or lr_schedule: {err}") from None
    collector = collector_class(replay, learner, agent)
    evaluator = Evaluator(  # agent k's eval.envs evaluation envs at k * E ...
        [spec.make(render_mode) for _ in range(K * settings.eval.envs)],
        [seed for s in seeds for seed in env_seeds(s, settings.eval.envs, "eval")],
        numpy_generators(seeds, "eval"),
        obs_shape,
        obs_space.dtype,
        device,
    )
    return Components(
        spec,
        envs,
        n_actions,
        learner,
        replay,
        build(cfg, "exploration"),
        build(cfg, "target_update"),
        build(cfg, "reward_clip"),
        numpy_generators(seeds, "exploration"),
        evaluator,
        device,
        lambda seed: Newcomer(
            flatten_parameters(make_network([seed])).detach()[0],
            functools.partial(torch_generators, [seed]),
            numpy_generators([seed], "replay")[0],
        ),
        collector,
        memory,
    )


def probe_memory(
    cfg: DictConfig, settings: TopLevel, spec: EnvSpec, render_mode: str | None, head: dict[str, int]
) -> int:
    """The memory estimate from one env's spaces, before K envs exist: a job that would not fit is refused
    here (``memory.check_memory``). Returns the estimate in bytes."""
    probe = spec.make(render_mode)
    check_env_state(probe)
    frame_bytes = check_rendering(probe, spec.id, settings.eval.video_max_width) if render_mode else 0
    space = probe.observation_space
    assert isinstance(probe.action_space, gym.spaces.Discrete) and isinstance(space, gym.spaces.Box)
    video = video_bytes(frame_bytes, settings)
    try:
        return check_memory(
            cfg, settings, space.shape, space.dtype, probe.action_space.n, spec.frame_stack, head, video
        )
    finally:
        probe.close()


def check_env_state(env: gym.Env) -> None:
    """An env whose state a checkpoint could not keep is refused now, by name (``envs.env_state``), not
    at its first checkpoint: the probe takes one step of an episode and has its state taken."""
    env.reset(seed=0)
    env.step(0)
    env_state(env)


def build_lr_schedule(cfg: DictConfig, settings: TopLevel, updates: Updates) -> Callable:
    """The lr_schedule group's factory; a schedule over the budget (``lr_schedule=linear_budget``) is
    told the gradient updates an agent's budget holds."""
    target = resolve_target("lr_schedule._target_", cfg.lr_schedule._target_, "lr_schedule")
    if "total_updates" not in inspect.signature(target).parameters:
        return build(cfg, "lr_schedule")
    env_steps = settings.budget.env_steps
    if env_steps is None:
        raise ConfigError(
            f"lr_schedule ({cfg.lr_schedule._target_}) anneals over the budget's updates, which needs "
            "budget.env_steps; set it, or choose lr_schedule=linear with its own total_iters"
        )
    phases = max(0, env_steps - updates.starts) // updates.every
    return build(cfg, "lr_schedule", total_updates=max(1, phases * updates.steps))


def check_rendering(env: gym.Env, env_id: str, max_width: int) -> int:
    """eval.video needs the env to render: refused now, before any run starts, if it cannot. Returns the
    bytes of one frame as a video keeps it (scaled to ``max_width``), for the memory estimate."""
    try:
        env.reset(seed=0)
        frame = env.render()
    except gym.error.DependencyNotInstalled as err:
        raise ConfigError(
            f"eval.video (true): {env_id} cannot render ({err}); `make install` installs Gymnasium's "
            "rendering extras, or set eval.video=false"
        ) from None
    if not isinstance(frame, np.ndarray) or frame.ndim != 3:
        raise ConfigError(f"eval.video (true): {env_id} renders no RGB frames; set eval.video=false")
    return as_frame(frame, max_width).nbytes


def learner_network_settings(cfg: DictConfig) -> dict[str, int]:
    """What the learner needs of the network (``PopulationLearner.network_settings``): {} for one output
    per action (the network is then built exactly as before distributional learners existed)."""
    settings = OmegaConf.to_container(cfg.learner, resolve=True)
    assert isinstance(settings, dict)
    learner_class = resolve_target("learner._target_", settings.pop("_target_"), "learner")
    if not (isinstance(learner_class, type) and issubclass(learner_class, PopulationLearner)):
        raise ConfigError(f"learner._target_ ({learner_class!r}) is not a PopulationLearner")
    try:
        network_settings = learner_class.network_settings(**{str(k): v for k, v in settings.items()})
    except (TypeError, ValueError) as err:
        raise ConfigError(f"learner.{err}") from None
    given = {str(k): v for k, v in settings.items()}
    message = learner_class.settings_advice(str(cfg.env.id), **given) if "env" in cfg else None
    if message:  # a warning, not a refusal: the bounds may be meant
        say(f"dqnrepro: warning: {message}", error=True)
    own_loss = learner_class.OWN_LOSS
    if own_loss and OmegaConf.to_container(cfg.loss, resolve=True) != default_config()["loss"]:
        raise ConfigError(
            f"loss ({OmegaConf.to_container(cfg.loss)}) does not apply to learner {learner_class.__name__}, "
            f"whose loss is its own ({own_loss}); leave the loss group at its default"
        )
    return network_settings
