"""A policy as an MLflow model: the ``dqnrepro`` flavour, logged as the model ``policy`` of its agent's run.

MLflow's pytorch flavour pickles the module (or exports it through torch._dynamo, which a training job
must not import); this flavour stores the policy file as it is (tensors and a JSON spec, loadable with
``torch.load(weights_only=True)``, no code), its spec beside it as ``spec.json`` for the UI, and the
``MLmodel`` file that names the flavour. The model is a LoggedModel of the run's experiment (MLflow 3:
the run page's "Logged models", ``models:/<model_id>``), linked to the run as its output at the agent's
last env step, and READY once its files are in.

Interface (a flavour's ``save_model``, and what the tracker and ``dqnrepro-evaluate`` call):

- ``save_model(path, mlflow_model, policy_file)``: the model's folder;
- ``log_policy_model(client, run_id, policy_file, step)`` -> its model id;
- ``policy_models(client, run_id)`` -> the run's policy models, newest first.
"""

from __future__ import annotations

import json
import shutil
import tempfile
from pathlib import Path
from typing import Any

FLAVOUR = "dqnrepro"
MODEL_NAME = "policy"
MODEL_NAMES = (MODEL_NAME, "best_policy")  # the final evaluation's policy, and eval.keep_best's
MODEL_TYPE = "dqnrepro-policy"
POLICY_FILE = "policy.pt"
SPEC_FILE = "spec.json"


def _spec_of(policy_file: Path) -> dict[str, Any]:
    import torch

    payload = torch.load(policy_file, map_location="cpu", weights_only=True)
    return json.loads(payload["spec"]) if isinstance(payload, dict) and "spec" in payload else {}


def save_model(path: str | Path, mlflow_model: Any, policy_file: str | Path) -> None:
    """The flavour's folder: the policy file, its spec as JSON, and ``MLmodel``."""
    folder = Path(path)
    folder.mkdir(parents=True)
    shutil.copyfile(policy_file, folder / POLICY_FILE)
    spec = _spec_of(folder / POLICY_FILE)
    (folder / SPEC_FILE).write_text(json.dumps(spec, indent=1))
    mlflow_model.add_flavor(
        FLAVOUR,
        policy=POLICY_FILE,
        spec=SPEC_FILE,
        format_version=spec.get("format_version"),
        dqnrepro_version=spec.get("dqnrepro_version"),
        env_id=(spec.get("env") or {}).get("id"),
        learner=(spec.get("learner") or {}).get("_target_"),
    )
    mlflow_model.save(str(folder / "MLmodel"))


def log_policy_model(
    client: Any, run_id: str, policy_file: str | Path, step: int, name: str = MODEL_NAME
) -> str:
    """Log ``policy_file`` as the model ``name`` of run ``run_id`` (its experiment's LoggedModel, the
    run's output at ``step``); returns the model id. A model whose files did not all arrive is FAILED."""
    from mlflow.entities import LoggedModelOutput, LoggedModelStatus
    from mlflow.models import Model

    run = client.get_run(run_id)
    spec = _spec_of(Path(policy_file))
    params = {
        "env_id": str((spec.get("env") or {}).get("id")),
        "learner": str((spec.get("learner") or {}).get("_target_")),
        "network": str((spec.get("network") or {}).get("_target_")),
    }
    model = client.create_logged_model(
        run.info.experiment_id, name=name, source_run_id=run_id, params=params, model_type=MODEL_TYPE
    )
    try:
        with tempfile.TemporaryDirectory(prefix="dqnrepro-model-") as tmp:
            mlflow_model = Model(
                artifact_path=model.artifact_location,
                model_uuid=model.model_id,
                run_id=run_id,
                model_id=model.model_id,
            )
            save_model(Path(tmp) / "model", mlflow_model, policy_file)
            client.log_model_artifacts(model.model_id, str(Path(tmp) / "model"))
        client.log_outputs(run_id, [LoggedModelOutput(model.model_id, step=step)])
    except BaseException:
        client.finalize_logged_model(model.model_id, LoggedModelStatus.FAILED)
        raise
    client.finalize_logged_model(model.model_id, LoggedModelStatus.READY)
    return str(model.model_id)


def policy_models(client: Any, run_id: str, name: str = MODEL_NAME) -> list[Any]:
    """The READY models ``name`` of run ``run_id`` (an id of hex digits), newest first."""
    if name not in MODEL_NAMES or not all(c in "0123456789abcdef" for c in run_id):
        raise ValueError(f"not a run id and policy model name: {run_id!r}, {name!r}")
    run = client.get_run(run_id)
    found = client.search_logged_models(
        [run.info.experiment_id], filter_string=f"source_run_id = '{run_id}' AND name = '{name}'"
    )
    ready = [m for m in found if str(m.status) in ("READY", "LoggedModelStatus.READY")]
    return sorted(ready, key=lambda m: m.creation_timestamp, reverse=True)
