"""A trained agent found from what names it (``dqnrepro-evaluate``'s SOURCE), refused by name if none.

    Agent                       one trained agent to play: where it came from, its policy's spec and weights,
                                the run and model it is of (and whether the store or the file says so)
    agents_of(source, store, only_seed, best)
                                the agents SOURCE names, only the one of a seed, or each one's best policy
    newest_job(root)            ``last``: the job folder whose agent finished most recently
    store_uri(store)            the MLflow store ``--store`` names (else ``MLFLOW_TRACKING_URI``, else
                                ``./mlflow.db``)
    LAST, RUN_ID, MODEL_URI     the SOURCE spellings that are not a path

What SOURCE may be, in the order they are tried:

- ``last``: the newest trained job under ``outputs/`` or ``multirun/`` (``newest_job``);
- a job's folder (its ``seed<N>/`` agents, each one), a multirun's folder (its jobs' agents), or one
  agent's ``seed<N>/`` folder;
- a policy file (``policy.pt``: weights and their spec, ``policy.py``) or an agent's ``checkpoint.pt``
  (its config and weights; a replay inside is mapped, not read);
- an MLflow run id (an agent's run: its logged model ``policy``, else its ``policy.pt`` artifact), or a
  model URI ``models:/<model_id>``, in the store ``--store`` names; a run id is looked up, never a store
  created, and nothing is written to it.

Everything loaded may come from anywhere: tensors and plain data only (``torch.load(weights_only=True)``,
no pickled code), and the config through the checks training applies (``policy.check_spec``).
"""

from __future__ import annotations

import re
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

RUN_ID = re.compile(r"^[0-9a-f]{32}$")
MODEL_URI = re.compile(r"^models:/(m-[0-9a-f]{32})$")
LAST = "last"
JOB_GLOBS = (
    "outputs/*/*/seed*/policy.pt",
    "multirun/*/*/*/seed*/policy.pt",
)  # Hydra's folders for runs, sweeps


@dataclass
class Agent:
    """One trained agent to play: where it came from, its policy's spec and weights."""

    label: str
    spec: dict[str, Any]
    online: dict[str, Any]
    run_id: str | None = None
    model_id: str | None = None
    # where run_id comes from: the store itself (a run id or model URI given), or what a file says of
    # itself, which anyone can write: a file's claim is logged as a claim, never as the evaluated run
    run_id_from_store: bool = False


def agents_of(source: str, store: str | None, only_seed: int | None, best: bool = False) -> list[Agent]:
    """The agents SOURCE names (see the module's docstring), refused by name if it names none; with
    ``best``, each one's policy of its best periodic evaluation."""
    from dqnrepro.config import ConfigError

    path = newest_job() if source == LAST else Path(source)
    if path.exists():
        agents = _agents_in_folder(path, best) if path.is_dir() else [_agent_of_file(path, path.parent.name)]
    elif RUN_ID.match(source) or MODEL_URI.match(source):
        agents = [_agent_of_run(source, store, best)]
    else:
        raise ConfigError(
            f"{source!r} is neither a file or folder here nor an MLflow run id (32 hex digits) or "
            "models:/<model_id>"
        )
    if only_seed is not None:
        agents = [a for a in agents if a.spec.get("trained", {}).get("seed") == only_seed]
        if not agents:
            raise ConfigError(f"--agent {only_seed}: no agent of seed {only_seed} in {source!r}")
    return agents


def newest_job(root: Path | None = None) -> Path:
    """``last``: the job folder under ``outputs/`` or ``multirun/`` (of the folder the command runs in)
    whose agent finished most recently (its ``seed<N>/policy.pt``, written when an agent finishes): a
    refused or still-running job, which has none, is never picked."""
    from dqnrepro.config import ConfigError

    root = root or Path.cwd()
    policies = [p for pattern in JOB_GLOBS for p in root.glob(pattern) if p.is_file() and not p.is_symlink()]
    if not policies:
        raise ConfigError(
            f"last: no trained job under {root / 'outputs'} or {root / 'multirun'} (a job's "
            "seed<N>/policy.pt is written when its agent finishes); give the job's folder or a run id"
        )
    return max(policies, key=lambda p: p.stat().st_mtime).parent.parent


def _agents_in_folder(folder: Path, best: bool = False) -> list[Agent]:
    from dqnrepro.config import ConfigError
    from dqnrepro.policy import BEST_POLICY

    files = (BEST_POLICY,) if best else ("policy.pt", "checkpoint.pt")
    for name in files:  # one agent's folder
        if (folder / name).is_file() and re.fullmatch(r"seed\d+", folder.name):
            return [_agent_of_file(folder / name, folder.name)]
    agent_dirs = sorted(folder.glob("seed*/"), key=lambda p: _seed_number(p.name))
    if not agent_dirs:  # a multirun's folder: its jobs' agents
        agent_dirs = sorted(folder.glob("*/seed*/"), key=lambda p: (p.parent.name, _seed_number(p.name)))
    agents = []
    for agent_dir in agent_dirs:
        file = next((agent_dir / f for f in files if (agent_dir / f).is_file()), agent_dir / files[0])
        if file.is_file() and re.fullmatch(r"seed\d+", agent_dir.name):
            agents.append(_agent_of_file(file, str(agent_dir.relative_to(folder))))
    if not agents:
        what = f"{BEST_POLICY} (written by eval.keep_best=true)" if best else "policy.pt or checkpoint.pt"
        raise ConfigError(
            f"{str(folder)!r} holds no trained agent (a seed<N>/ folder with {what}, written when an agent "
            "finishes): give a job's folder, an agent's folder or file, or a run id"
        )
    return agents


def _seed_number(name: str) -> int:
    digits = name.removeprefix("seed")
    return int(digits) if digits.isdigit() else -1


def _agent_of_file(path: Path, label: str) -> Agent:
    """A policy file, or an agent's checkpoint (whose config gives the spec)."""
    import torch

    from dqnrepro.checkpoint import check_entries
    from dqnrepro.config import ConfigError
    from dqnrepro.policy import POLICY_KIND, read_policy

    try:
        check_entries(path)
        payload = torch.load(path, map_location="cpu", weights_only=True, mmap=True)
    except ConfigError as err:
        raise ConfigError(f"{str(path)!r}: {str(err).split(': ', 1)[-1]}") from None
    except Exception as err:
        raise ConfigError(
            f"{str(path)!r} cannot be read as tensors and plain data ({type(err).__name__}: "
            f"{str(err)[:160]}): it is not a dqnrepro policy or checkpoint"
        ) from None
    if isinstance(payload, dict) and payload.get("kind") == POLICY_KIND:
        spec, online = read_policy(path)
        return Agent(_label(label, spec), spec, online, spec.get("trained", {}).get("run_id"))
    if isinstance(payload, dict) and payload.get("kind") == "population":
        raise ConfigError(
            f"{str(path)!r} is a population checkpoint (a job's whole state, to resume from): evaluate the "
            "job's folder or one of its seed<N>/ agents"
        )
    if isinstance(payload, dict) and payload and all(isinstance(v, torch.Tensor) for v in payload.values()):
        read_policy(path)  # bare weights: it says what to evaluate instead
    if not (isinstance(payload, dict) and isinstance(payload.get("config"), dict) and "online" in payload):
        raise ConfigError(f"{str(path)!r} is neither a dqnrepro policy nor an agent's checkpoint")
    online = {k: v.clone() for k, v in payload["online"].items()}  # off the mapped file
    spec = _spec_of_config(payload["config"], str(path), payload)
    return Agent(_label(label, spec), spec, online, payload.get("run_id"))


def _label(label: str, spec: dict[str, Any]) -> str:
    """An agent as its folder names it (``seed0``, ``3/seed1``), or, for a file moved out of its job, as
    its run is named (``cartpole/seed0``) from what the file says of itself."""
    if re.fullmatch(r"(.+/)?seed\d+", label):
        return label
    trained = spec.get("trained", {})
    if trained.get("seed") is not None:
        return f"{trained.get('experiment') or 'agent'}/seed{trained['seed']}"
    return label or "agent"


def _spec_of_config(config: dict, where: str, payload: dict) -> dict[str, Any]:
    """A policy's spec from the training config of an agent's checkpoint (spaces from its env)."""
    import gymnasium as gym
    from omegaconf import OmegaConf

    from dqnrepro.config import ConfigError, build, check_targets
    from dqnrepro.policy import ACTING_GROUPS, check_spec, policy_spec

    if not all(isinstance(config.get(g), dict) for g in ACTING_GROUPS):
        raise ConfigError(f"{where!r}: its config lacks the sections {', '.join(ACTING_GROUPS)}")
    check_targets({g: config[g] for g in ACTING_GROUPS})
    probe = build(OmegaConf.create({"env": config["env"]}), "env").make()
    try:
        space, actions = probe.observation_space, probe.action_space
        assert isinstance(space, gym.spaces.Box) and isinstance(actions, gym.spaces.Discrete)
        trained = {
            "seed": payload.get("seed"),
            "run_id": payload.get("run_id"),
            "env_steps": payload.get("env_step"),
        }
        spec = policy_spec(config, tuple(space.shape), space.dtype, int(actions.n), trained)
    finally:
        probe.close()
    check_spec(spec, where)
    return spec


def store_uri(store: str | None) -> str:
    import os

    from dqnrepro.tracking import resolve_tracking_uri

    if store:
        os.environ.pop("MLFLOW_TRACKING_URI", None)  # --store wins
    return resolve_tracking_uri(store, key="--store")


def _client(uri: str) -> Any:
    """A client of an existing store (a run id is looked up, never a store created)."""
    from mlflow.tracking import MlflowClient

    from dqnrepro.tracking.opening import check_existing_store

    check_existing_store(
        uri,
        "the store {shown!r} does not exist: give the store the run was logged to with --store (a run id "
        "is looked up, never a store created)",
    )
    return MlflowClient(tracking_uri=uri)


def _agent_of_run(source: str, store: str | None, best: bool = False) -> Agent:
    """An agent's run (its policy model, else its policy.pt artifact), or a model URI."""
    from mlflow.exceptions import MlflowException

    from dqnrepro.config import ConfigError
    from dqnrepro.policy import BEST_MODEL
    from dqnrepro.policy_model import MODEL_NAME, POLICY_FILE, policy_models
    from dqnrepro.uris import without_credentials

    uri = store_uri(store)
    client = _client(uri)
    shown = without_credentials(uri)
    try:
        if match := MODEL_URI.match(source):
            model_id = match.group(1)
            run_id = client.get_logged_model(model_id).source_run_id
        else:
            run_id = source
            models = policy_models(client, run_id, BEST_MODEL if best else MODEL_NAME)
            model_id = models[0].model_id if models else None
            if best and model_id is None:
                raise ConfigError(
                    f"run {run_id} has no model {BEST_MODEL} (it trained without eval.keep_best)"
                )
        with tempfile.TemporaryDirectory(prefix="dqnrepro-evaluate-") as tmp:
            if model_id is not None:
                import mlflow.artifacts

                location = client.get_logged_model(
                    model_id
                ).artifact_location  # this store's, not a registry's
                got = mlflow.artifacts.download_artifacts(  # from this store (a server's mlflow-artifacts:)
                    f"{location}/{POLICY_FILE}", dst_path=tmp, tracking_uri=uri
                )
                file = Path(got)
            else:
                file = Path(client.download_artifacts(run_id, POLICY_FILE, tmp))
            return _agent_of_downloaded(file, run_id, model_id)
    except MlflowException as err:
        raise ConfigError(
            f"{source}: not found in the store {shown!r} ({str(err).splitlines()[0][:160]}): give the store "
            "it was logged to with --store"
        ) from None


def _agent_of_downloaded(file: Path, run_id: str | None, model_id: str | None) -> Agent:
    from dqnrepro.policy import read_policy

    spec, online = read_policy(file)
    label = f"run {run_id}" + (f" (model {model_id})" if model_id else "")
    return Agent(label, spec, online, run_id, model_id, run_id_from_store=True)
