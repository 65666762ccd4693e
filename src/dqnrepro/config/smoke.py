"""``smoke=true``: any preset cut to a run of seconds, to check that it runs (never a result).

Interface:
- ``SMOKE_SETTINGS``: what every smoke job sets; the store's collector adds its own
  (``collectors.Collector.SMOKE``).
- ``apply_smoke(cfg)``: the config with them applied (after the preset and the command line), or as it
  is when ``smoke`` is false.
"""

from __future__ import annotations

from omegaconf import DictConfig, OmegaConf

from dqnrepro.collection import collector_of

# smoke=true: any preset in seconds, to check that it runs (never a result): 300 env steps per agent,
# 150-step episodes, one eval episode on one env; and the store's collector's own
# (collectors.Collector.SMOKE): a 2,000-transition replay (an Atari preset otherwise allocates Nature's
# 1M frames) and 5 single updates of 32 from env step 295, or a rollout of one step per env.
SMOKE_SETTINGS = {
    "budget.env_steps": 300,
    "budget.episodes": None,
    "budget.stop_when_solved": False,
    "budget.confirm_episodes": 0,  # (it confirms a stop, which smoke never makes)
    "env.max_episode_steps": 150,
    "eval.episodes": 1,
    "eval.envs": 1,
    "eval.every_env_steps": None,
    "logging.train_every_env_steps": 50,
    "checkpoint.every_env_steps": None,
}


def apply_smoke(cfg: DictConfig) -> DictConfig:
    """``smoke=true``: the job's settings cut to a run of seconds (``SMOKE_SETTINGS``), whatever the
    preset; the rest (networks, learner, env and its preprocessing) stays the preset's."""
    if not cfg.get("smoke"):
        return cfg
    cfg = cfg.copy()
    collector = collector_of(OmegaConf.select(cfg, "replay._target_"))
    for key, value in {**SMOKE_SETTINGS, **collector.SMOKE}.items():
        OmegaConf.update(cfg, key, value, merge=True, force_add=True)
    return cfg
