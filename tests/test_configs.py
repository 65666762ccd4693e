"""Every option of every config group composes and instantiates; every preset runs in a smoke mode."""

import dataclasses
import functools

import pytest
import torch
from mlflow.entities import RunStatus
from omegaconf import OmegaConf

from conftest import EXPERIMENTS, GROUPS, compose_config, options
from dqnrepro.build import learner_network_settings
from dqnrepro.config import CONF_DIR, apply_command_line_choices, build, trained_config, validate
from dqnrepro.policy import read_policy, rebuild
from dqnrepro.seeding import numpy_generators, stream_seed, torch_generators

RUNTIME = {
    "network": dict(
        obs_shape=(4,), n_actions=2, num_agents=2, init_generators=torch_generators([0, 1], "network")
    ),
    "replay": dict(
        num_agents=2,
        obs_shape=(4,),
        obs_dtype=torch.float32,
        device="cpu",
        sample_generators=numpy_generators([0, 1], "replay"),
    ),
}


# observations each network option is made for
OBS_SHAPES = {"nature_cnn": (4, 84, 84), "minatar_cnn": (10, 10, 4)}


def test_every_group_has_its_required_options():
    required = {
        "network": {"mlp", "dueling_mlp", "nature_cnn", "minatar_cnn"},
        "replay": {"uniform", "prioritized", "rollout"},
        "exploration": {"exponential", "linear", "constant"},
        "target_update": {"hard", "soft", "soft_and_hard"},
        "reward_clip": {"none", "clip", "sign"},
        "loss": {"huber", "mse"},
        "optimizer": {"adamw", "adam", "rmsprop", "radam"},
        "lr_schedule": {"constant", "linear", "linear_budget"},
        "learner": {"dqn", "pqn"},
        "env": {"cartpole", "acrobot", "mountaincar", "atari_pong"}
        | {f"minatar_{g}" for g in ("breakout", "space_invaders", "asterix", "freeway", "seaquest")},
    }
    for group in GROUPS:
        assert required[group] <= set(options(group)), group
    presets = {
        "cartpole",
        "cartpole_corrected",
        "cartpole_paper",
        "cartpole_tuned",
        "minatar_dqn",
        "nature_dqn",
    }
    assert presets | {"ablation_cartpole", "ablation_minatar"} <= set(EXPERIMENTS)
    rainbow = {"rainbow_cartpole", "rainbow_minatar", "ablation_rainbow_cartpole", "ablation_rainbow_minatar"}
    assert rainbow | {f"{name}_atari" for name in ("rainbow", "c51", "qr", "iqn")} <= set(EXPERIMENTS)
    assert set(options("ablation")) == {"dqn", "double", "dueling", "per", "nstep3", "all"}


@pytest.mark.parametrize("group,option", [(g, o) for g in GROUPS for o in options(g)])
def test_option_composes_and_instantiates(group, option):
    cfg = compose_config([f"{group}={option}"])
    validate(cfg)
    runtime = dict(RUNTIME.get(group, {}))
    obs_shape = OBS_SHAPES.get(option, (4,))
    if group == "network":
        runtime["obs_shape"] = obs_shape
    if group == "learner":  # built from the other groups and agent.*, as the loop builds it
        runtime = dict(
            network=build(cfg, "network", **RUNTIME["network"], **learner_network_settings(cfg)),
            make_optimizer=build(cfg, "optimizer"),
            loss=build(cfg, "loss"),
            gamma=0.99,
            agent_streams=functools.partial(torch_generators, [0, 1]),
        )
    if option == "linear_budget":  # the loop counts the budget's updates
        runtime["total_updates"] = 20
    component = build(cfg, group, **runtime)
    if group == "learner":
        assert component.num_agents == 2
        assert component.greedy_actions(torch.zeros(2, 3, 4)).shape == (2, 3)
    if group == "optimizer":
        flat = torch.zeros(2, 10, requires_grad=True)  # the learner's one flat parameter tensor
        component = component([flat])
        assert isinstance(component, torch.optim.Optimizer)
        flat.grad = torch.ones_like(flat)
        component.step()
        assert (flat < 0).all()
    if group == "lr_schedule":
        optimizer = torch.optim.Adam([torch.nn.Parameter(torch.zeros(1))], lr=1.0)
        schedule = component(optimizer)
        if option == "constant":
            assert schedule is None
            return
        for _ in range(schedule.total_iters + 5):
            optimizer.step()
            schedule.step()
        assert optimizer.param_groups[0]["lr"] == pytest.approx(schedule.end_factor)
    if group == "network":
        assert component(torch.zeros(2, 5, *obs_shape)).shape == (2, 5, 2)
    if group == "env":
        env = component.make()
        obs, _ = env.reset(seed=0)
        assert env.observation_space.contains(obs) and env.observation_space.shape[:1] == (
            component.frame_stack or env.observation_space.shape[0],
        )
    assert component is not None


@pytest.mark.parametrize("experiment", EXPERIMENTS)
def test_every_experiment_preset_runs_in_smoke_mode(experiment, train, client):
    # smoke=true (config.smoke.SMOKE_SETTINGS): a small replay (Nature's 1M frames would take 7 GB per agent),
    # episodes cut at 150 steps (an evaluation game of Pong lasts thousands) and 5 updates (an IQN Atari
    # update is ~0.4 s here); a rollout of one step per env, learned over at every iteration
    result = train([f"+experiment={experiment}", "num_seeds=2", "smoke=true"])
    # E envs per agent step E env steps per iteration: the budget ends at the first multiple of E past 300
    preset = compose_config([f"+experiment={experiment}"])
    envs = preset.env.num_envs
    assert len(result.agents) == 2 and result.env_steps == -(-300 // envs) * envs
    for agent in result.agents:
        run = client.get_run(agent.run_id)
        assert run.info.status == RunStatus.to_string(RunStatus.FINISHED)
        assert run.data.tags["study"] == result.study
        assert agent.checkpoint.exists()
    # the policy file alone rebuilds the agent: greedy on the final evaluation's env seed, it plays the
    # very episode that evaluation scored (one episode in smoke mode; Atari evaluates with an epsilon)
    agent = result.agents[0]
    policy = rebuild(*read_policy(agent.checkpoint.parent / "policy.pt"), torch.device("cpu"))
    env = policy.env.make()
    obs, _ = env.reset(seed=stream_seed(agent.seed, "eval"))
    total, done = 0.0, False
    while not done:
        obs, reward, terminated, truncated, _ = env.step(policy.act(obs))
        total, done = total + float(reward), terminated or truncated
    if preset.eval.epsilon == 0:
        assert total == agent.final_eval_mean


def test_command_line_choice_beats_the_preset_and_starts_from_its_own_defaults():
    overrides = [
        "+experiment=cartpole_paper",
        "optimizer=rmsprop",
        "target_update=hard",
        "target_update.period=7",
    ]
    cfg = apply_command_line_choices(compose_config(overrides), overrides)
    assert cfg.optimizer._target_ == "dqnrepro.fast.optimizers.RMSprop"
    assert cfg.optimizer.lr == 2.5e-4  # rmsprop's own lr, not the paper's AdamW 1e-4
    assert "amsgrad" not in cfg.optimizer
    assert dict(cfg.target_update) == {
        "_target_": "dqnrepro.target_update.HardUpdate",
        "period": 7,
        "unit": "env_steps",
    }  # no tau carried over from the paper's rule
    assert cfg.agent.bootstrap_on_truncation is False  # the rest of the preset still applies
    assert cfg.replay.capacity == 1000  # groups not chosen on the command line keep the preset's settings
    validate(cfg)


def test_a_jobs_config_is_derived_once_and_never_rewritten():
    overrides = [
        "+experiment=cartpole",
        "optimizer=rmsprop",
        "smoke=true",
        "tracking_uri=http://u:pw@localhost:5000",
    ]
    cfg = compose_config(overrides)
    before = OmegaConf.to_container(cfg)
    trained = trained_config(cfg, overrides)
    assert OmegaConf.to_container(cfg) == before  # Hydra's composition is left as it came
    assert trained.composed.optimizer._target_ == "dqnrepro.fast.optimizers.RMSprop"  # the choice applied
    assert trained.settings.budget.env_steps == 300 and trained.settings.smoke  # and smoke
    with pytest.raises(dataclasses.FrozenInstanceError):  # the typed settings cannot be rewritten
        trained.settings.budget.env_steps = 1  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        trained.settings.budget = trained.settings.budget  # type: ignore[misc]
    # the record: the composed config resolved, Hydra's section and the store's password left out
    assert "hydra" not in trained.resolved and trained.resolved["tracking_uri"] == "http://localhost:5000"
    assert trained.resolved["budget"] == OmegaConf.to_container(trained.composed.budget, resolve=True)


@pytest.mark.parametrize("experiment", ["ablation_cartpole", "ablation_minatar"])
def test_ablation_variants_switch_on_one_ingredient_each(experiment):
    expected = {  # variant -> (replay, n_step, dueling, double)
        "dqn": ("UniformReplay", 1, False, False),
        "double": ("UniformReplay", 1, False, True),
        "dueling": ("UniformReplay", 1, True, False),
        "per": ("PrioritizedReplay", 1, False, False),
        "nstep3": ("UniformReplay", 3, False, False),
        "all": ("PrioritizedReplay", 3, True, True),
    }
    base = compose_config([f"+experiment={experiment}"])
    for variant, (replay, n_step, dueling, double) in expected.items():
        for overrides in (
            [f"ablation={variant}", f"+experiment={experiment}"],
            [f"+experiment={experiment}", f"ablation={variant}"],
        ):
            cfg = compose_config(overrides)
            validate(cfg)
            got = (
                cfg.replay._target_.rsplit(".", 1)[1],
                cfg.replay.n_step,
                cfg.network.dueling,
                cfg.agent.double_dqn,
            )
            assert got == (replay, n_step, dueling, double), (overrides, got)
            assert (
                cfg.replay.capacity == base.replay.capacity and cfg.budget == base.budget
            )  # the preset's own
            if replay == "PrioritizedReplay":
                assert cfg.replay.beta_steps == cfg.budget.env_steps  # beta reaches 1 at the budget's end


RAINBOW = ("PrioritizedReplay", 3, True, True, "C51Learner", True, "ConstantEpsilon")


@pytest.mark.parametrize("experiment", ["ablation_rainbow_cartpole", "ablation_rainbow_minatar"])
def test_rainbow_ablation_variants_remove_one_ingredient_each(experiment):
    # (replay, n_step, dueling, double, learner, noisy, exploration), one ingredient off per variant
    off = {
        "full": {},
        "no_double": {3: False},
        "no_dueling": {2: False},
        "no_per": {0: "UniformReplay"},
        "nstep1": {1: 1},
        "no_distributional": {4: "DQNLearner"},
        "no_noisy" if experiment.endswith("cartpole") else "no_noisy_minatar": {5: False, 6: "LinearDecay"},
    }
    base = compose_config([f"+experiment={experiment}"])
    sweep = OmegaConf.load(CONF_DIR / "experiment" / f"{experiment}.yaml").hydra.sweeper.params
    assert sweep.rainbow_ablation.split(",") == list(off)
    for variant, changes in off.items():
        expected = tuple(changes.get(i, value) for i, value in enumerate(RAINBOW))
        for overrides in (
            [f"rainbow_ablation={variant}", f"+experiment={experiment}"],
            [f"+experiment={experiment}", f"rainbow_ablation={variant}"],
        ):
            cfg = compose_config(overrides)
            validate(cfg)  # no key of a removed ingredient carried over (alpha into uniform replay, ...)
            got = (
                cfg.replay._target_.rsplit(".", 1)[1],
                cfg.replay.n_step,
                cfg.network.dueling,
                cfg.agent.double_dqn,
                cfg.learner._target_.rsplit(".", 1)[1],
                cfg.network.noisy,
                cfg.exploration._target_.rsplit(".", 1)[1],
            )
            assert got == expected, (overrides, got)
            assert cfg.replay.capacity == base.replay.capacity and cfg.budget == base.budget


@pytest.mark.parametrize("experiment", EXPERIMENTS)
def test_every_preset_passes_the_check_before_hydra_writes(experiment, tmp_path):
    """The command line's first check (SweepCallback.on_run_start) resolves each section in place:
    a preset whose settings name another section (`beta_steps: ${budget.env_steps}`) passes, as it
    trains (a copy of one section alone, which could not resolve them, refused rainbow_cartpole)."""
    from hydra import compose, initialize_config_dir

    from dqnrepro.config import check_before_hydra

    overrides = [f"+experiment={experiment}", f"hydra.run.dir={tmp_path / 'run'}"]
    with initialize_config_dir(version_base="1.3", config_dir=str(CONF_DIR)):
        cfg = compose("train", overrides=overrides, return_hydra_config=True)
    from hydra.core.hydra_config import HydraConfig

    HydraConfig.instance().set_config(cfg)
    check_before_hydra(cfg, run_dir=True)
    assert not (tmp_path / "run").exists()
