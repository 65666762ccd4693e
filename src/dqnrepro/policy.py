"""The policy file: what a trained agent needs to act, and nothing it needs only to learn.

``seed<N>/policy.pt`` (and the MLflow model ``policy`` of the agent's run) holds one agent's online
weights, per layer, plus a spec in plain JSON: the ``env``, ``network`` and ``learner`` sections of the
config it trained with (the env id and its preprocessing, the network's shape, the learner's action
rule: C51's support, QR's quantiles, IQN's fractions, noisy layers), the observation and action spaces,
the precision, the project's version and numerics revision, and where it came from (seed, run id,
env steps, final evaluation). It is loadable without the training config or its checkpoint.

Interface:

- ``policy_spec(resolved, obs_shape, obs_dtype, n_actions, trained)`` -> the spec, from a job's config;
- ``save_policy(path, spec, online)`` / ``read_policy(path)`` -> ``(spec, online)``, checked;
- ``rebuild(spec, online, device)`` -> a ``Policy``: ``env`` (the ``EnvSpec`` that makes its env, as
  evaluation made it) and ``act(obs) -> action`` (greedy: a noisy network with its mean weights).

A policy file may come from anywhere: it is loaded with ``torch.load(weights_only=True)`` (tensors and
plain data only, no pickled code), its spec's sections go through the checks training applies to the
same config groups (every ``_target_`` a component, every key one its constructor takes, of its type),
and its weights must be exactly the rebuilt network's (names and shapes).
"""

from __future__ import annotations

import functools
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from omegaconf import OmegaConf

from dqnrepro import NUMERICS_REVISION, __version__, registry
from dqnrepro.build import learner_network_settings
from dqnrepro.checkpoint import check_entries
from dqnrepro.config.choices import default_config
from dqnrepro.config.components import build, check_component_keys, check_targets
from dqnrepro.envs import EnvSpec
from dqnrepro.errors import ConfigError
from dqnrepro.files import atomic_write, loads_json
from dqnrepro.learners import PopulationLearner
from dqnrepro.memory import available_bytes
from dqnrepro.seeding import torch_generators

POLICY_KIND = "policy"
POLICY_FORMAT = 1
ACTING_GROUPS = ("env", "network", "learner")  # the config groups a policy needs to act
OBS_DTYPES = ("float32", "float64", "uint8", "bool", "int64")
BEST_POLICY = "best_policy.pt"  # eval.keep_best: seed<N>/best_policy.pt, the MLflow model best_policy
BEST_MODEL = "best_policy"


class PolicyError(ConfigError):
    """A policy file that cannot be used; the message names the file and what to do."""


def policy_spec(
    resolved: dict, obs_shape: tuple[int, ...], obs_dtype: np.dtype, n_actions: int, trained: dict
) -> dict[str, Any]:
    """The spec of a policy trained with config ``resolved`` (plain JSON)."""
    used = registry.plugins_used({group: resolved[group] for group in ACTING_GROUPS})
    return {
        "kind": POLICY_KIND,
        "format_version": POLICY_FORMAT,
        "dqnrepro_version": __version__,
        "numerics": NUMERICS_REVISION,
        **({"plugins": used} if used else {}),  # the plugins it needs to be played, by distribution
        **{group: resolved[group] for group in ACTING_GROUPS},
        "precision": resolved.get("precision", "fp32"),
        "observation": {"shape": [int(n) for n in obs_shape], "dtype": np.dtype(obs_dtype).name},
        "actions": int(n_actions),
        "trained": trained,
    }


def save_policy(path: Path, spec: dict[str, Any], online: dict[str, torch.Tensor]) -> Path:
    """The policy file, written atomically: the spec as JSON text beside the weights."""
    payload = {
        "kind": POLICY_KIND,
        "format_version": POLICY_FORMAT,
        "spec": json.dumps(spec),
        "online": online,
    }
    return atomic_write(path, lambda tmp: torch.save(payload, tmp))


def read_policy(path: Path) -> tuple[dict[str, Any], dict[str, torch.Tensor]]:
    """A policy file's spec and weights, refused by name if it is not one dqnrepro wrote."""
    shown = str(path)

    def refuse(why: str) -> PolicyError:
        return PolicyError(f"policy {shown!r}: {why}")

    if not path.is_file():
        raise refuse("no such file")
    try:
        check_entries(path)
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except ConfigError as err:
        raise refuse(str(err).split(": ", 1)[-1]) from None
    except Exception as err:
        raise refuse(
            f"cannot be read as tensors and plain data ({type(err).__name__}: {str(err)[:160]}); it is not "
            "a dqnrepro policy (never load it with weights_only=False unless you trust where it came from)"
        ) from None
    if isinstance(payload, dict) and all(isinstance(v, torch.Tensor) for v in payload.values()):
        raise refuse(
            "bare weights without a spec (a policy.pt written before policies described themselves): "
            "evaluate the checkpoint.pt beside it, which holds its config"
        )
    if not isinstance(payload, dict) or payload.get("kind") != POLICY_KIND:
        raise refuse("not a dqnrepro policy file")
    if payload.get("format_version") != POLICY_FORMAT:
        raise refuse(f"policy format {payload.get('format_version')!r}; this dqnrepro reads {POLICY_FORMAT}")
    try:
        spec = loads_json(payload["spec"], "its spec")
    except ConfigError as err:
        raise refuse(str(err)) from None
    except (TypeError, ValueError) as err:
        raise refuse(f"its spec is not JSON ({err})") from None
    online = payload.get("online")
    if not isinstance(online, dict) or not all(isinstance(v, torch.Tensor) for v in online.values()):
        raise refuse("its weights are not a dict of tensors")
    check_spec(spec, shown)
    return spec, online


def best_so_far(path: Path) -> float:
    """The evaluation a kept best policy scored (-inf if there is none, or it cannot be read)."""
    if not path.is_file():
        return float("-inf")
    try:
        spec, _ = read_policy(path)
        return float(spec["trained"]["eval_mean"])
    except (PolicyError, KeyError, TypeError, ValueError):
        return float("-inf")


def check_spec(spec: Any, where: str) -> None:
    """A spec's shape, then its config sections through training's checks for the same groups."""

    def refuse(why: str) -> PolicyError:
        return PolicyError(f"policy {where!r}: {why}")

    if not isinstance(spec, dict) or not all(isinstance(spec.get(g), dict) for g in ACTING_GROUPS):
        raise refuse(f"its spec needs the config sections {', '.join(ACTING_GROUPS)}")
    obs = spec.get("observation")
    if not (
        isinstance(obs, dict)
        and isinstance(obs.get("shape"), list)
        and 1 <= len(obs["shape"]) <= 4
        and all(isinstance(n, int) and 0 < n <= 1 << 16 for n in obs["shape"])
        and obs.get("dtype") in OBS_DTYPES
    ):
        raise refuse(f"its observation ({obs!r}) is not a shape of 1-4 sizes and one of {OBS_DTYPES}")
    actions = spec.get("actions")
    if not isinstance(actions, int) or isinstance(actions, bool) or not 1 <= actions <= 1 << 16:
        raise refuse(f"its actions ({actions!r}) are not a number of discrete actions")
    if spec.get("precision", "fp32") not in ("fp32", "bf16"):
        raise refuse(f"its precision ({spec.get('precision')!r}) is not fp32 or bf16")
    cfg = OmegaConf.create({**default_config(), **{g: spec[g] for g in ACTING_GROUPS}})
    try:
        registry.check_plugins_installed(spec.get("plugins"), "it")
    except ConfigError as err:
        raise refuse(str(err)) from None
    try:
        check_targets({g: spec[g] for g in ACTING_GROUPS})
        for group in ACTING_GROUPS:
            check_component_keys(cfg, group)
    except ConfigError as err:
        raise refuse(f"its spec's {err}") from None


@dataclass
class Policy:
    """A trained agent, rebuilt to act: its env's spec and its greedy action rule."""

    spec: dict[str, Any]
    env: EnvSpec
    learner: PopulationLearner  # one agent (K = 1)
    device: torch.device

    def act(self, obs: np.ndarray) -> int:
        """The greedy action for one observation (a noisy network with its mean weights)."""
        batch = torch.as_tensor(np.asarray(obs)[None, None], device=self.device)
        return int(self.learner.greedy_actions(batch)[0, 0])

    @property
    def solved_score(self) -> float:
        return float(self.env.solved_score)


def rebuild(spec: dict[str, Any], online: dict[str, torch.Tensor], device: torch.device) -> Policy:
    """The policy of ``spec`` with weights ``online``, built as training built its network and learner
    (one agent); its env's spaces must be the spec's."""
    cfg = OmegaConf.create({**default_config(), **{g: spec[g] for g in ACTING_GROUPS}})
    env: EnvSpec = build(cfg, "env")
    check_spaces_match(env, spec)
    obs_shape, n_actions = tuple(spec["observation"]["shape"]), int(spec["actions"])
    check_size(cfg, obs_shape, n_actions, online, device)
    network = _network(cfg, obs_shape, n_actions, init_generators=torch_generators([0], "network")).to(device)
    learner: PopulationLearner = build(
        cfg,
        "learner",
        network=network,
        make_optimizer=lambda params: torch.optim.SGD(params, lr=0.0),  # it acts; it never steps
        loss=build(cfg, "loss"),
        gamma=0.99,
        agent_streams=functools.partial(torch_generators, [0]),
        precision=str(spec.get("precision", "fp32")),
    )
    expected = {k: tuple(v.shape) for k, v in learner.online.state_dict().items()}
    given = {k: tuple(v.shape) for k, v in online.items()}
    if expected != given:
        wrong = sorted(set(expected.items()) ^ set(given.items()))[:3]
        raise PolicyError(
            f"policy weights do not fit the network its spec builds (first differences: {wrong}); the "
            "file is damaged or its spec was edited"
        )
    with torch.no_grad():
        learner.online.load_state_dict({k: v.to(device) for k, v in online.items()})
    return Policy(spec, env, learner, device)


def _network(cfg: Any, obs_shape: tuple, n_actions: int, **extra: Any) -> torch.nn.Module:
    """One agent's network as training built it (its learner's head settings included)."""
    return build(
        cfg,
        "network",
        obs_shape=obs_shape,
        n_actions=n_actions,
        num_agents=1,
        **learner_network_settings(cfg),
        **extra,
    )


PLAYING_COPIES = 3  # the online weights, the target network a learner holds, the file's tensors
MEMORY_SHARE = 0.8  # of what the machine has, as training's max_memory_fraction defaults to


def check_size(
    cfg: Any, obs_shape: tuple, n_actions: int, online: dict[str, torch.Tensor], device: torch.device
) -> None:
    """Before anything is allocated: the network the spec builds (counted on the meta device) holds as
    many numbers as the file's weights, and playing it fits in memory (a crafted spec of 200,000-wide
    layers would otherwise allocate until the machine gives out)."""
    with torch.device("meta"):
        network = _network(cfg, obs_shape, n_actions)
    built = sum(t.numel() for t in network.state_dict().values())
    given = sum(t.numel() for t in online.values())
    if built != given:
        raise PolicyError(
            f"policy weights do not fit the network its spec builds ({built:,} numbers; the file holds "
            f"{given:,}): the file is damaged or its spec was edited"
        )
    needed, have = PLAYING_COPIES * 4 * built, available_bytes(device)
    if needed > MEMORY_SHARE * have:
        raise PolicyError(
            f"playing it needs about {needed / 2**30:.1f} GiB (a network of {built:,} numbers, "
            f"{PLAYING_COPIES} copies) but {device.type} has {have / 2**30:.1f} GiB available; evaluate it "
            "on a machine with more memory"
        )


def check_spaces_match(env: EnvSpec, spec: dict[str, Any]) -> None:
    """The env the spec makes must have the spaces the policy was trained on (a changed env version or
    preprocessing would feed it observations it never saw)."""
    probe = env.make()
    try:
        space, actions = probe.observation_space, probe.action_space
        assert isinstance(space, gym.spaces.Box) and isinstance(actions, gym.spaces.Discrete)
        found = ([int(n) for n in space.shape], np.dtype(space.dtype).name, int(actions.n))
    finally:
        probe.close()
    wanted = (spec["observation"]["shape"], spec["observation"]["dtype"], spec["actions"])
    if found != wanted:
        raise PolicyError(
            f"env {env.id} now has observations {found[0]} ({found[1]}) and {found[2]} actions; the policy "
            f"was trained on {wanted[0]} ({wanted[1]}) and {wanted[2]}: evaluate it with the versions it "
            "trained with"
        )
