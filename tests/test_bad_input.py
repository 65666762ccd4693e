"""Bad input stops the program before training or any MLflow run starts, naming the key and the fix."""

import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import mlflow
import pytest
import torch
from hydra.errors import ConfigCompositionException, HydraException
from mlflow.tracking import MlflowClient

from conftest import compose_config, subprocess_env, train_cli
from dqnrepro.checkpoint import save_checkpoint
from dqnrepro.config import ConfigError
from dqnrepro.train import run_training

BAD = [
    (
        ["learner=c51", "learner.v_min=5", "learner.v_max=1"],
        r"learner\.v_min \(5\) must be below v_max \(1\)",
    ),
    (["learner=c51", "learner.num_atoms=1"], r"learner\.num_atoms \(1\) must be >= 2"),
    (["learner=qr", "learner.num_quantiles=0"], r"learner\.num_quantiles \(0\) must be >= 1"),
    (["learner=qr", "learner.kappa=-1"], r"learner\.kappa \(-1\) must be >= 0"),
    (["learner=iqn", "learner.num_tau_samples=0"], r"learner\.num_tau_samples \(0\) must be >= 1"),
    (
        ["learner=iqn", "learner.quantile_embedding_dim=0"],
        r"learner\.quantile_embedding_dim \(0\) must be >= 1",
    ),
    (
        ["learner=c51", "loss=mse"],
        r"loss \(.*MSELoss.*\) does not apply to learner C51Learner, whose loss is its own",
    ),
    (
        ["learner=qr", "loss.delta=2"],
        r"does not apply to learner QRLearner, whose loss is its own \(quantile Huber\)",
    ),
    (["network.noisy=true", "network.sigma0=0"], r"network\.sigma0 \(0\) must be > 0 for a noisy layer"),
    (["optimizer.lr=-0.001"], r"optimizer\.lr \(-0\.001\) must be a finite number > 0"),
    (["env.num_envs=0"], r"env\.num_envs \(0\) must be >= 1"),
    (
        ["env.num_envs=3"],
        r"replay\.capacity \(50000\) must be a multiple of env\.num_envs \(3\).*e\.g\. 49998",
    ),
    (
        ["budget.stop_when_solved=true"],
        r"budget\.stop_when_solved \(true\) needs a periodic evaluation.*eval\.every_env_steps \(None\)",
    ),
    (["budget.stop_score=nan"], r"budget\.stop_score \(nan\) must be a finite return or null"),
    (
        ["budget.confirm_episodes=10"],
        r"budget\.confirm_episodes \(10\) must be 0, or >= 1 with budget\.stop_when",
    ),
    (
        ["budget.stop_when_solved=true", "eval.every_env_steps=1000", "budget.confirm_episodes=-1"],
        r"budget\.confirm_episodes \(-1\) must be 0, or >= 1",
    ),
    (["objective=median"], r"objective \('median'\) must be 'iqm' or 'mean'.*'unsolved_then_core_s'"),
    (
        ["agent.batch_size=256", "replay.capacity=100"],
        r"replay\.capacity \(100\) is smaller than agent\.batch_size \(256\)",
    ),
    (["agent.gamma=1.5"], r"agent\.gamma \(1\.5\) must be in \[0, 1\]"),
    (["agent.gamma=-0.1"], r"agent\.gamma"),
    (["env.id=NoSuchEnv-v9"], r"env\.id \('NoSuchEnv-v9'\) is not a registered Gymnasium environment"),
    (["env.id=Pendulum-v1"], r"env\.id \('Pendulum-v1'\) has action space Box.*Discrete"),
    (["num_seeds=0"], r"num_seeds \(0\) must be >= 1"),
    (["+agent.gama=0.9"], r"gama"),
    (
        ["+replay.capcity=10"],
        r"replay\.capcity is not a setting of .*UniformReplay; did you mean replay\.capacity\? "
        r"allowed: capacity, n_step",
    ),
    (["replay.n_step=0"], r"replay\.n_step \(0\) must be >= 1"),
    (["replay=prioritized", "replay.alpha=-1"], r"replay\.alpha \(-1\) must be >= 0"),
    (["replay=prioritized", "replay.beta_start=1.5"], r"replay\.beta_start \(1\.5\) must be in \[0, 1\]"),
    (["+no_such_key=1"], r"no_such_key"),
    (["agent.batch_size=abc"], r"agent\.batch_size"),
    (["budget.env_steps=null", "budget.episodes=null"], r"budget.*needs at least one of"),
    (["budget.episodes=-5"], r"budget\.episodes \(-5\)"),
    (["exploration.end=2"], r"exploration\.end \(2\) must be a probability in \[0, 1\]"),
    (["target_update=hard", "target_update.unit=frames"], r"target_update\.unit \('frames'\) must be one of"),
    (["network.activation=sigmoidish"], r"network\.activation \('sigmoidish'\) is not one of"),
    (["device=tpu"], r"device \('tpu'\)"),
    (["eval.epsilon=1.2"], r"eval\.epsilon \(1\.2\)"),
    (
        ["eval.video=true", "eval.video_episodes=11"],
        r"eval\.video_episodes \(11\).*at most eval\.episodes \(10\)",
    ),
    (["eval.video=true", "eval.video_max_frames=0"], r"eval\.video_max_frames \(0\) must be >= 1"),
    (["eval.video=true", "eval.video_max_width=8"], r"eval\.video_max_width \(8\) must be in \[16, 1920\]"),
    (["objective=median"], r"objective \('median'\) must be 'iqm' or 'mean'"),
    (["num_seeds=two"], r"num_seeds"),
    (  # contradictory: learning would never start
        ["budget.env_steps=500", "agent.learning_starts=1000"],
        r"agent\.learning_starts \(1000\) is beyond budget\.env_steps \(500\): the agents would never learn",
    ),
    (["network=nature_cnn"], r"network\.obs_shape \(\(4,\)\) is not an image"),  # a CNN on CartPole's vector
    (["checkpoint.every_env_steps=0"], r"checkpoint\.every_env_steps \(0\) must be >= 1"),
    (["logging.server_wait_s=-1"], r"logging\.server_wait_s \(-1\.0\) must be >= 0"),
    (
        ["logging.mlflow_process=elsewhere"],
        r"logging\.mlflow_process \('elsewhere'\) must be one of auto, separate, inline",
    ),
    (["num_seeds=3", "population_size=4"], r"population_size \(4\) must be null or in \[1, num_seeds = 3\]"),
    (["num_seeds=3", "population_size=0"], r"population_size \(0\) must be null or in \[1, num_seeds = 3\]"),
    (
        ["num_seeds=3", "population_size=2", "optimizer._target_=torch.optim.Adam"],
        r"population_size \(2\) < num_seeds \(3\) hands rows to new agents.*dqnrepro\.fast\.optimizers",
    ),
    (
        ["num_seeds=3", "population_size=2", "fast_paths=false"],
        r"population_size \(2\) < num_seeds \(3\) needs fast_paths=true",
    ),
    (["+learner.fast_paths=false"], r"learner\.fast_paths is set by the loop at build time"),
    (["debug.nan_agent=3"], r"debug\.nan_agent \(3\) must be an agent index"),
    (
        ["env=minatar_breakout", "env.id=MinAtar/Pong-v1"],
        r"env\.id \('MinAtar/Pong-v1'\) is not a MinAtar game",
    ),
    (["env=atari_pong", "env.frame_skip=0"], r"env\.frame_skip \(0\) must be >= 1"),
    (["output_dir=/proc/dqnrepro-out"], r"output_dir \('/proc/dqnrepro-out'\) is not writable"),
    (["tracking_uri=http://127.0.0.1:9"], r"tracking_uri \('http://127\.0\.0\.1:9'\) cannot be reached"),
    (["resume=/no/such/checkpoint.pt"], r"resume: checkpoint '/no/such/checkpoint\.pt' does not exist"),
    # component keys of the wrong type, refused from the constructor's annotations
    (
        ["optimizer.lr=abc"],
        r"optimizer\.lr \('abc'\) must be float \(the type of dqnrepro\.fast\.optimizers\.AdamW",
    ),
    (["replay.capacity=abc"], r"replay\.capacity \('abc'\) must be int \(the type of .*UniformReplay's"),
    (["replay.capacity=1e5"], r"replay\.capacity \(100000\.0\) must be int"),
    (["target_update.tau=abc"], r"target_update\.tau \('abc'\) must be float \(the type of .*SoftUpdate's"),
    (["network.hidden_sizes=[64,x]"], r"network\.hidden_sizes \(\[64, 'x'\]\) must be a list of int"),
    (["optimizer.amsgrad=1"], r"optimizer\.amsgrad \(1\) must be bool"),
    (["+learner.gamma=0.5"], r"learner\.gamma is set by the loop at build time \(from agent\.\*"),
    (["+learner.atoms=51"], r"learner\.atoms is not a setting of .*DQNLearner; allowed: none"),
    (["+network.tau_embedding_dim=8"], r"network\.tau_embedding_dim is set by the loop at build time"),
    # a learner's keys pass through **shared to its base class: checked all the same, by the walk up
    (["learner=qr", "learner.kappa=abc"], r"learner\.kappa \('abc'\) must be float \(the type of .*QR"),
    (["learner=c51", "+learner.num_atom=3"], r"learner\.num_atom is not a .*did you mean learner\.num_atoms"),
    (["learner=iqn", "+learner.double_dqn=true"], r"learner\.double_dqn is set by the loop at build time"),
    (["divergence.check_every_env_steps=0"], r"divergence\.check_every_env_steps \(0\) must be >= 1"),
    # names that would be paths, and targets from outside the project
    (["study=.."], r"study \('\.\.'\) must be a study name: a name of 1-200 bytes without '/'"),
    (
        ["experiment_name=../../../x"],
        r"experiment_name \('\.\./\.\./\.\./x'\) must be an MLflow experiment name",
    ),
    (["experiment_name="], r"experiment_name \(''\) must be an MLflow experiment name"),
    (["network=../env/cartpole"], r"network \('\.\./env/cartpole'\) must be an option in conf/network/"),
    (["seed=-1"], r"seed \(-1\) must be >= 0"),
    # memory estimated before anything is allocated (each far beyond any machine's)
    (["replay.capacity=1000000000000"], r"needs about \d+\.\d GiB \(replay .*replay\.capacity 1000000000000"),
    (
        ["num_seeds=100000"],
        r"needs about .* x 100000 rows.*lower replay\.capacity, num_seeds, population_size",
    ),
    (["network.hidden_sizes=[10000000000]"], r"needs about .*networks and optimiser \d+\.\d GiB"),
    (["max_memory_fraction=0"], r"max_memory_fraction \(0\.0\) must be in \(0, 1\]"),
    (  # a video's frames wait in memory until its GIF is written
        ["eval.video=true", "eval.episodes=100", "eval.video_episodes=100", "eval.video_max_frames=10000000"],
        r"needs about .*videos \d+\.\d GiB: eval\.video_episodes x eval\.video_max_frames frames",
    ),
    # refused with the right key, not the learner's (an infinite lr passed the old "> 0" check)
    (["optimizer.lr=inf"], r"optimizer\.lr \(inf\) must be a finite number > 0"),
    (["optimizer=adam", "optimizer.eps=nan"], r"optimizer\.eps \(nan\) must be a finite number >= 0"),
    # a deleted component setting would silently take its class default
    (["~optimizer.lr"], r"~optimizer\.lr: a component's setting is not deleted"),
    (["experiment_name=" + "x" * 300], r"experiment_name \('x+'\.\.\.\) must be .* 1-200 bytes"),
    (
        ["optimizer._target_=torch.optim.LBFGS"],
        r"optimizer\._target_ \('torch\.optim\.LBFGS'\) is not a registered optimizer component",
    ),
]


def _config_in(tmp_path, overrides):
    """The cartpole preset with its own store and output folder under tmp_path."""
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    fixed = [
        "+experiment=cartpole_corrected",
        f"tracking_uri={uri}",
        f"output_dir={tmp_path / 'out'}",
        "logging.progress=false",
    ]
    return compose_config([*fixed, *overrides]), uri


@pytest.mark.parametrize("overrides,message", BAD, ids=[" ".join(o) for o, _ in BAD])
def test_bad_value_is_refused_before_any_run(overrides, message, tmp_path):
    cfg, _ = _config_in(tmp_path, overrides)
    with pytest.raises(ConfigError, match=message):
        run_training(cfg, overrides)
    # Nothing was logged: no store was even created, so no run can be left RUNNING.
    assert not (tmp_path / "mlflow.db").exists()


def _corrupt(tmp_path):
    path = tmp_path / "corrupt" / "checkpoint.pt"
    path.parent.mkdir()
    path.write_bytes(b"PK\x03\x04 half a file")
    return path


def _other_format(tmp_path):
    path = tmp_path / "old" / "checkpoint.pt"
    path.parent.mkdir()
    payload = {"format_version": 2, "kind": "population", "dqnrepro_version": "9.0.0", "config": {}}
    torch.save(payload, path)
    return path


def _per_agent(tmp_path):
    return save_checkpoint(
        tmp_path / "job" / "seed0" / "checkpoint.pt", {"dqnrepro_version": "0.1.0", "seed": 0}
    )


class _Payload:  # any class: a weights_only load refuses to build it
    def __reduce__(self):
        return (print, ("this would have run",))


def _code(tmp_path):
    path = tmp_path / "evil" / "checkpoint.pt"
    path.parent.mkdir()
    torch.save({"kind": "population", "x": _Payload()}, path)
    return path


def _inflating(tmp_path):
    """A torch checkpoint whose tensor record is 256 MiB of zeros, deflated into a file of ~0.3 MiB."""
    import zipfile

    plain, path = tmp_path / "plain.pt", tmp_path / "bomb" / "checkpoint.pt"
    path.parent.mkdir()
    torch.save({"kind": "population", "x": torch.zeros(4)}, plain)
    with zipfile.ZipFile(plain) as source, zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as bomb:
        for entry in source.infolist():
            if entry.filename.endswith("/data/0"):
                with bomb.open(entry.filename, "w", force_zip64=True) as record:
                    for _ in range(256):
                        record.write(bytes(2**20))
            else:
                bomb.writestr(entry.filename, source.read(entry))
    return path


def _folder(tmp_path):
    (tmp_path / "a_folder").mkdir()
    return tmp_path / "a_folder"


def _fifo(tmp_path):
    os.mkfifo(tmp_path / "pipe.pt")  # reading it would wait forever
    return tmp_path / "pipe.pt"


def _endless(tmp_path):
    (tmp_path / "zero.pt").symlink_to("/dev/zero")  # reading it would never end
    return tmp_path / "zero.pt"


BAD_FILES = [
    (
        _folder,
        r"resume \('.*a_folder'\) is a folder: give the job's checkpoint\.pt \(e\.g\. resume=.*a_folder/",
    ),
    (_fifo, r"resume \('.*pipe\.pt'\) is not a regular file"),
    (_endless, r"resume \('.*zero\.pt'\) is not a regular file"),
    (
        _corrupt,
        r"checkpoint '.*corrupt/checkpoint\.pt' cannot be read .*it is corrupt or not a dqnrepro checkpoint",
    ),
    (_other_format, r"is in checkpoint format 2 \(written by dqnrepro 9\.0\.0\).*reads format 1"),
    (_per_agent, r"is not a population checkpoint .*resume from the job folder's checkpoint\.pt"),
    (_code, r"holds objects other than tensors and plain data.*never load it with weights_only=False"),
    (
        _inflating,
        r"holds compressed entries \('.*' and \d more, 0\.25 GiB once inflated from a 0\.\d MiB file\)",
    ),
]


@pytest.mark.parametrize(
    "make_file,message",
    BAD_FILES,
    ids=["folder", "fifo", "dev-zero", "corrupt", "other-format", "per-agent", "code", "inflating"],
)
def test_bad_checkpoint_is_refused_before_any_run(make_file, message, tmp_path):
    overrides = [f"resume={make_file(tmp_path)}"]
    cfg, _ = _config_in(tmp_path, overrides)
    with pytest.raises(ConfigError, match=message):
        run_training(cfg, overrides)
    assert not (tmp_path / "mlflow.db").exists()


def test_a_checkpoint_is_sized_from_its_zip_directory_before_it_is_loaded(tmp_path):
    from dqnrepro.checkpoint import CheckpointError, check_entries

    path = save_checkpoint(tmp_path / "checkpoint.pt", {"kind": "population", "x": torch.zeros(2**18)})
    size = check_entries(path)
    assert 2**20 <= size <= path.stat().st_size  # the tensor's 1 MiB and the rest, never more than the file
    with pytest.raises(CheckpointError, match=r"needs 0\.0 GiB to load and this machine has 0\.0 GiB"):
        check_entries(path, max_bytes=2**19)


def test_resume_from_an_unknown_run_id_is_refused_and_starts_no_run(tmp_path):
    overrides = ["resume=0123456789abcdef0123456789abcdef"]
    cfg, uri = _config_in(tmp_path, overrides)
    with pytest.raises(
        ConfigError, match=r"resume \('0123456789abcdef0123456789abcdef'\) is neither a checkpoint"
    ):
        run_training(cfg, overrides)
    client = MlflowClient(uri)
    assert not client.search_runs([e.experiment_id for e in client.search_experiments()])


def test_unknown_option_is_refused_by_composition():
    with pytest.raises((ConfigCompositionException, HydraException), match="replay"):
        compose_config(["replay=no_such_replay"])


def test_unknown_key_without_plus_is_refused_by_composition():
    with pytest.raises((ConfigCompositionException, HydraException), match="no_such_key"):
        compose_config(["no_such_key=1"])


CLI_BAD = [
    ("agent.gamma=2", "agent.gamma (2.0) must be in [0, 1]"),
    ("optimizer.lr=abc", "optimizer.lr ('abc') must be float (the type"),  # a component key
    # an installed plugin's learner (examples/dqnrepro-munchausen), its keys behind **shared
    ("learner=munchausen learner.alpha=abc", "learner.alpha ('abc') must be float (the type of"),
    ("learner=munchausen +learner.tua=0.1", "learner.tua is not a setting of dqnrepro_munchausen."),
]


@pytest.mark.parametrize("override,message", CLI_BAD, ids=[o for o, _ in CLI_BAD])
def test_cli_prints_a_clear_error_and_starts_no_run(override, message, tmp_path):
    """Refused before Hydra writes anything: no run folder, no log, no store."""
    out = subprocess.run(
        [sys.executable, "-m", "dqnrepro.train", "+experiment=cartpole_corrected", *override.split()],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
        env=subprocess_env(),
    )
    assert out.returncode == 2
    assert f"dqnrepro: configuration error: {message}" in out.stderr
    assert "Traceback" not in out.stderr
    assert not (tmp_path / "mlflow.db").exists()
    assert not list(tmp_path.iterdir())  # judged before Hydra writes: no .hydra/, no train.log


class _BreaksMidEpisode(gym.Wrapper):
    """CartPole whose simulator raises after 150 steps, as a crashing environment would."""

    def __init__(self):
        super().__init__(gym.make("CartPole-v1"))
        self.steps = 0

    def step(self, action):
        self.steps += 1
        if self.steps > 150:
            raise RuntimeError("simulator crashed")
        return self.env.step(action)


gym.register(id="DqnreproTest/BreaksMidEpisode-v0", entry_point=_BreaksMidEpisode)


def test_run_that_fails_mid_training_is_marked_failed(tmp_path):
    """An error after the runs started leaves them FAILED with the reason, never RUNNING."""
    cfg, uri = _config_in(
        tmp_path,
        [
            "num_seeds=2",
            "budget.env_steps=1000",
            "agent.learning_starts=50",
            "agent.batch_size=16",
            "env.id=DqnreproTest/BreaksMidEpisode-v0",
        ],
    )
    with pytest.raises(RuntimeError, match="simulator crashed"):
        run_training(cfg, [])
    client = MlflowClient(uri)
    runs = client.search_runs([client.get_experiment_by_name("cartpole_corrected").experiment_id])
    assert len(runs) == 2
    for run in runs:
        assert run.info.status == "FAILED"
        assert run.data.tags["status_reason"] == "RuntimeError: simulator crashed"
        assert (
            len(client.get_metric_history(run.info.run_id, "episode/return")) > 0
        )  # what was logged is kept
    assert mlflow.active_run() is None


def test_a_target_outside_the_project_never_runs(tmp_path):
    source = tmp_path / "source.txt"
    source.write_text("anything readable")
    stolen = tmp_path / "stolen.txt"
    overrides = [
        "reward_clip._target_=shutil.copyfile",
        f"+reward_clip.src={source}",
        f"+reward_clip.dst={stolen}",
    ]
    cfg, _ = _config_in(tmp_path, overrides)
    with pytest.raises(
        ConfigError,
        match=r"reward_clip\._target_ \('shutil\.copyfile'\) is not a registered reward_clip component",
    ):
        run_training(cfg, overrides)
    assert not stolen.exists() and not (tmp_path / "mlflow.db").exists()


def _tree(root) -> dict[str, bytes | None]:
    files = sorted(root.rglob("*"))
    return {str(p.relative_to(root)): (p.read_bytes() if p.is_file() else None) for p in files}


# Refusals only the job itself can judge, after Hydra would have made its folder: nothing is written for
# them either (hydra_folder defers the folder, .hydra/ and train.log until the job is accepted).
JOB_REFUSALS = {
    "a tracking server that does not answer": ("tracking_uri=http://127.0.0.1:{port}", "tracking_uri"),
    "an output folder under a file": ("output_dir={d}/a-file/job", "is not writable"),
    "a checkpoint that is not there": ("resume={d}/gone/checkpoint.pt", "does not exist"),
    "more memory than the machine has": ("max_memory_fraction=0.000001", "memory"),
    "an output folder holding others' files": ("output_dir={d}/kept", "already holds"),
}


@pytest.mark.parametrize("case", list(JOB_REFUSALS))
def test_a_job_refused_after_composition_leaves_every_file_as_it_was(case, tmp_path):
    from conftest import _free_port

    (tmp_path / "a-file").write_text("mine")
    (tmp_path / "kept").mkdir()
    (tmp_path / "kept" / "notes.txt").write_text("mine too")
    before = _tree(tmp_path)
    override, message = JOB_REFUSALS[case]
    out = train_cli(
        [
            "+experiment=cartpole_corrected",
            "logging.server_wait_s=1",
            override.format(d=tmp_path, port=_free_port()),
        ],
        tmp_path,
        timeout=180,
    )
    assert out.returncode == 2 and "dqnrepro: configuration error:" in out.stderr, out.stderr[-2000:]
    assert message in out.stderr and "Traceback" not in out.stderr, out.stderr[-2000:]
    after = {k: v for k, v in _tree(tmp_path).items() if not k.startswith("mlflow.db")}  # the store: its own
    assert after == before, sorted(set(after) ^ set(before))  # no outputs/, no .hydra/, no train.log


def test_an_accepted_job_keeps_its_log_and_hydra_record_in_its_own_folder(tmp_path):
    out = train_cli(
        [
            "+experiment=cartpole_corrected",
            "budget.env_steps=1500",
            "eval.episodes=1",
            "logging.progress=false",
            f"output_dir={tmp_path / 'job'}",
        ],
        tmp_path,
        timeout=180,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    assert not (tmp_path / "outputs").exists()  # no second folder holding only Hydra's files
    log = (tmp_path / "job" / "train.log").read_text()
    assert "job cartpole_corrected: study" in log and "seed 0 finished at env step 1500" in log
    record = tmp_path / "job" / ".hydra"
    assert sorted(p.name for p in record.iterdir()) == ["config.yaml", "hydra.yaml", "overrides.yaml"]
    hydra = (record / "hydra.yaml").read_text()
    assert "dir: outputs/${experiment_name}/${now:%Y-%m-%d_%H-%M-%S}" in hydra  # as written
    assert f"output_dir: {tmp_path / 'job'}" in hydra
    assert "budget.env_steps=1500" in (record / "overrides.yaml").read_text()


MISSPELT = {
    "a key": (
        ["+experiment=cartpole", "budget.env_step=1000"],
        "budget.env_step: no such key in budget (did you mean budget.env_steps?); a setting is changed, "
        "never added, from the command line",
    ),
    "a top-level key": (["num_seed=3"], "num_seed: no such key (did you mean num_seeds or seed?)"),
    "a preset": (["+experiment=cartpol"], "experiment=cartpol: no such preset (did you mean cartpole or "),
    "an option": (["optimizer=adamm"], "optimizer=adamm: no such optimizer option (did you mean adam or "),
    "a plugin's option": (
        ["learner=munchausn"],
        "learner=munchausn: no such learner option (did you mean munchausen?)",
    ),
}


@pytest.mark.parametrize("case", list(MISSPELT))
def test_a_misspelt_name_gets_the_nearest_real_ones_not_hydras_advice(case, tmp_path):
    args, said = MISSPELT[case]
    for command in (
        [sys.executable, "-m", "dqnrepro.train"],
        [str(Path(sys.executable).parent / "dqnrepro-train")],
    ):
        out = subprocess.run(
            [*command, *args], cwd=tmp_path, capture_output=True, text=True, timeout=120, env=subprocess_env()
        )
        assert out.returncode == 2 and f"dqnrepro: configuration error: {said}" in out.stderr, out.stderr[
            -1500:
        ]
        assert "To append to your config use" not in out.stderr and "Traceback" not in out.stderr
        assert "dqnrepro-train --help lists the presets, groups and keys" in out.stderr
        assert not list(tmp_path.iterdir())
