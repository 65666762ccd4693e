"""The console scripts: dqnrepro-train's --help read from the config files (every preset, group, option and
key; a new preset file shows up), without importing torch, Hydra or MLflow; Hydra's tab completion; a
smoke training through the script with its train.log, then its evaluation."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

from conftest import CONF, ROOT, options, subprocess_env
from dqnrepro.usage import train_help

SCRIPTS = Path(sys.executable).parent


def test_train_help_lists_what_the_config_files_hold_without_heavy_imports(tmp_path):
    heavy = "('torch', 'hydra', 'mlflow', 'omegaconf')"
    probe = "import sys; from dqnrepro.usage import train_help; train_help(); "
    probe += f"print([m for m in {heavy} if m in sys.modules])"
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, env=subprocess_env())
    assert out.stdout.strip() == "[]", out.stderr
    text = train_help()
    for group in ("experiment", "ablation", "rainbow_ablation", "hparams_search"):
        for preset in (CONF / group).glob("*.yaml"):
            assert f"  {preset.stem} " in text, preset
    for group in ("network", "replay", "exploration", "learner", "env", "optimizer", "target_update"):
        line = next(row for row in text.splitlines() if row.startswith(f"  {group} "))
        own, _, plugged = line.split(None, 1)[1].partition("  (plugins: ")
        listed = own.split(" | ") + (plugged.rstrip(")").split(" | ") if plugged else [])
        assert sorted(listed) == options(group), group  # the installed plugins' options too
    for key in (
        "seed=0",
        "smoke=false",
        "plan=false",
        "budget.env_steps=50_000",
        "eval.every_env_steps=null",
    ):
        assert any(row.split()[:1] == [key] for row in text.splitlines()), key
    # read from the files as they are: a new preset is listed with its header's first line
    conf = tmp_path / "conf"
    shutil.copytree(CONF, conf)
    (conf / "experiment" / "brand_new.yaml").write_text("# @package _global_\n# A preset added just now.\n")
    assert "  brand_new " in train_help(conf) and "A preset added just now." in train_help(conf)


def test_the_console_scripts_train_complete_and_evaluate(tmp_path):
    env = subprocess_env()
    helped = subprocess.run([SCRIPTS / "dqnrepro-train", "--help"], capture_output=True, text=True, env=env)
    assert helped.returncode == 0 and "+experiment=PRESET" in helped.stdout
    module = subprocess.run(
        [sys.executable, "-m", "dqnrepro.train", "--help"], capture_output=True, text=True, env=env
    )
    assert module.returncode == 0 and module.stdout == helped.stdout  # the same page, not Hydra's
    completion = subprocess.run(
        [SCRIPTS / "dqnrepro-train", "-sc", "query=bash"],
        capture_output=True,
        text=True,
        env={**env, "COMP_LINE": "dqnrepro-train +experiment=cartpole_t"},
    )
    assert completion.stdout.split() == ["+experiment=cartpole_tuned"], completion.stderr
    trained = subprocess.run(
        [SCRIPTS / "dqnrepro-train", "+experiment=cartpole", "smoke=true", "logging.progress=false"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    assert trained.returncode == 0, trained.stderr[-2000:]
    (job,) = tmp_path.glob("outputs/cartpole/*")
    log = (job / "train.log").read_text()
    assert "[dqnrepro][INFO] job cartpole: study cartpole-" in log
    assert "seed 0 finished at env step 304" in log and "final greedy eval over seeds" in log
    assert "CartPole-v1: NOT SOLVED" in log  # the result the job printed, in its log too
    played = subprocess.run(
        [SCRIPTS / "dqnrepro-evaluate", str(job), "--episodes", "2", "--seed", "3"],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    assert played.returncode == 0 and "env seeds 3..4" in played.stdout, played.stderr[-2000:]


def test_make_help_shows_the_port_it_will_use_and_evaluations_are_ignored_and_cleaned():
    done = subprocess.run(["make", "help", "PORT=6123"], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert "http://127.0.0.1:6123" in done.stdout and "$(" not in done.stdout, done.stdout
    video = "evaluations/2026-12-25_10-00-00/seed0.gif"
    ignored = subprocess.run(["git", "check-ignore", "-q", video], cwd=ROOT)
    assert ignored.returncode == 0  # dqnrepro-evaluate's default output folder is not offered to git
    cleaned = subprocess.run(["make", "-n", "clean"], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert " evaluations " in cleaned.stdout, cleaned.stdout


def test_the_bar_keeps_the_return_at_80_columns_and_a_stop_on_solving_is_said(tmp_path):
    done = subprocess.run(
        [sys.executable, "-m", "dqnrepro.train", "+experiment=cartpole", f"output_dir={tmp_path / 'job'}"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
        env=subprocess_env(COLUMNS="80"),
    )
    assert done.returncode == 0, done.stderr[-2000:]
    bars = [line for line in done.stderr.replace("\r", "\n").splitlines() if "|" in line and "%" in line]
    assert bars and all(len(b) <= 80 and b.startswith("cartpole ret ") for b in bars), bars[-3:]
    assert all(len(b.split("|")[1]) >= 8 for b in bars), bars[-3:]  # the bar itself keeps its width
    assert " 100%|" in bars[-1]  # it ends at what ran, not frozen part-way
    stop = [line for line in done.stdout.splitlines() if "(budget.stop_when_solved)" in line]
    assert len(stop) == 1 and stop[0].startswith("seed 0: stops at env step "), done.stdout[-2000:]
    assert f"policy: {tmp_path / 'job' / 'seed0' / 'policy.pt'}" in done.stdout
    assert "training episodes at 500:" in done.stdout and "(the paper's success rate)" in done.stdout


def test_help_lists_every_groups_keys_and_one_groups_options_whole():
    from dqnrepro.usage import group_help, help_text

    page = help_text(["--help"])
    for line in (
        "    env.num_envs=1              int    E, the envs each agent acts in at once (budgets and periods "
        "sum them)",
        "    replay.n_step=1          int    >1: n-step returns (Sutton 1988; Rainbow, Hessel et al. 2018), "
        "cut at episode ends",
        "    optimizer.lr=1.0e-3      float",
    ):
        assert line in page.splitlines(), line
    assert (
        "  exploration=linear: Linear decay (Mnih et al. 2015: 1.0 -> 0.1 over the first 1M frames), after "
        "an optional warm-up at `start`." in page
    )  # the header's whole first sentence, not cut at "et al."
    one = help_text(["--help", "optimizer"]).splitlines()
    assert one[0] == "optimizer (default adam): optimizer=OPTION, then optimizer.KEY=VALUE for its keys"
    assert [line.split(":")[0].strip() for line in one if line.startswith("  optimizer=")] == [
        "optimizer=adam",
        "optimizer=adamw",
        "optimizer=radam",
        "optimizer=rmsprop",
    ]
    assert "    optimizer.centered=true  bool" in one
    assert "(plugins" not in group_help("learner") and "learner=munchausen:" in group_help("learner")
    assert "not a component group" in group_help("optimiser")
