"""The plain sections of the config (``budget``, ``agent``, ``eval``, ``logging``, ``checkpoint``,
``divergence``, ``debug`` and the top-level keys) as typed dataclasses: what ``validation.validate``
returns and every part of a job reads. They are frozen: a job's settings, once derived, are never
rewritten in place.

Interface:
- ``TopLevel``: the top-level keys and every section below them (``rows``: the agents trained at once).
- ``Budget``, ``AgentSettings``, ``EvalSettings``, ``LoggingSettings``, ``CheckpointSettings``,
  ``DivergenceSettings``, ``DebugSettings``: one section each, every key with its default and unit.
- ``MLFLOW_PROCESS``, ``OBJECTIVES``, ``PRECISIONS``: the values ``logging.mlflow_process``, ``objective``
  and ``precision`` allow.
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class Budget:
    env_steps: int | None = None  # env steps per agent
    episodes: int | None = None  # episodes per agent
    # an agent ends when a periodic greedy evaluation (eval.every_env_steps) first reaches stop_score,
    # then gets its final evaluation as any agent does
    stop_when_solved: bool = False
    # the periodic eval's mean that stops it; None: the env's solved_score. A higher bar trades later
    # stops for fewer agents stopped on a lucky evaluation that their final one, on fresh episodes, misses
    stop_score: float | None = None
    # a periodic eval at stop_score stops the agent only if its policy also reaches it over this many
    # fresh episodes at once (0: it stops at once); time to solve still counts from the first eval there
    confirm_episodes: int = 0


@dataclass(frozen=True)
class AgentSettings:
    gamma: float = 0.99
    batch_size: int = 64
    learning_starts: int = 1000  # env steps
    train_every: int = 1  # env steps between learning phases
    gradient_steps: int = 1  # gradient updates per learning phase
    double_dqn: bool = False
    bootstrap_on_truncation: bool = True
    grad_clip_value: float | None = None
    grad_clip_norm: float | None = 10.0


@dataclass(frozen=True)
class EvalSettings:
    episodes: int = 10
    epsilon: float = 0.0
    every_env_steps: int | None = None
    envs: int = 1  # evaluation envs per agent, playing its episodes at once (one forward for all)
    video: bool = False  # record the first episodes of each agent's final evaluation as a GIF
    video_episodes: int = 1
    video_max_frames: int = 1_000  # per video: a longer episode's video stops there
    video_max_width: int = 320  # pixels: larger frames are scaled down, tiny ones (MinAtar) up
    keep_best: bool = False  # seed<N>/best_policy.pt: the policy at its best periodic evaluation


@dataclass(frozen=True)
class LoggingSettings:
    train_every_env_steps: int = 1000
    flush_every_s: float = 10.0
    server_wait_s: float = 60.0  # at the end, how long to keep retrying an unreachable tracking server
    locked_store_wait_s: float = 60.0  # how long a write waits for a SQLite store another process locked
    progress: bool = True
    mlflow: bool = True
    mlflow_process: str = "auto"  # where MLflow runs: MLFLOW_PROCESS below


@dataclass(frozen=True)
class CheckpointSettings:
    every_env_steps: int | None = 10_000  # population checkpoints (null: only on a stop signal)


@dataclass(frozen=True)
class DivergenceSettings:
    # env steps between checks that every agent's weights are finite (an agent that fails it is FAILED,
    # the others go on); null: at every logging window, on the window's mean loss and Q-value
    check_every_env_steps: int | None = None


@dataclass(frozen=True)
class DebugSettings:
    nan_weights_at_env_step: int | None = None  # fault injection: set one agent's weights to NaN then
    nan_agent: int = 0  # (agent index); what a diverging agent looks like, for tests


# logging.mlflow_process: "separate", the job's MLflow client in a process of its own (its import overlaps
# the job's start-up); "inline", in the job's process; "auto", separate unless MLflow is imported already
MLFLOW_PROCESS = ("auto", "separate", "inline")
OBJECTIVES = ("iqm", "mean", "unsolved_then_core_s")  # what a job returns to a sweeper
PRECISIONS = ("fp32", "bf16")  # the `precision` key's options


@dataclass(frozen=True)
class TopLevel:
    experiment_name: str = "default"
    study: str | None = None
    seed: int = 0
    num_seeds: int = 1
    population_size: int | None = None  # rows trained at once (null: num_seeds); the rest queue for a row
    device: str = "cpu"
    torch_threads: int = 1
    flush_denormal: bool = True
    precision: str = "fp32"  # bf16: the learner's matrix products in bfloat16 (opt-in; changes numerics)
    fast_paths: bool = True  # false: the plain torch / MLflow paths the fast ones are tested against
    tracking_uri: str | None = None
    output_dir: str | None = None
    objective: str = "iqm"
    resume: str | None = None
    ray_accept_exposure: bool = False  # a local Ray sweep outside a loopback-only network namespace
    plan: bool = False  # estimate the launch's cost (plan.py) and exit before anything is written
    smoke: bool = False  # cut the job to seconds (SMOKE_SETTINGS): does the preset run at all
    max_memory_fraction: float = 0.8  # refuse a job whose estimated memory exceeds this share of what is free
    budget: Budget = field(default_factory=Budget)
    agent: AgentSettings = field(default_factory=AgentSettings)
    eval: EvalSettings = field(default_factory=EvalSettings)
    logging: LoggingSettings = field(default_factory=LoggingSettings)
    checkpoint: CheckpointSettings = field(default_factory=CheckpointSettings)
    divergence: DivergenceSettings = field(default_factory=DivergenceSettings)
    debug: DebugSettings = field(default_factory=DebugSettings)

    @property
    def rows(self) -> int:
        """S, the agents trained at once: ``population_size``, or every seed."""
        return self.num_seeds if self.population_size is None else self.population_size
