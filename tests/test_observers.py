"""The loop's seam for observers (``dqnrepro.observers``): an observer sees the phases in the order the
contract says and changes nothing the job trains; the pilot of ``plan=true`` measures through it and
leaves every class and instance as it found them."""

from __future__ import annotations

import inspect
import json
import time

import numpy as np
import torch

from conftest import compose_config
from dqnrepro.checkpointer import PopulationCheckpointer
from dqnrepro.job import prepare_job
from dqnrepro.lifecycle import AgentLifecycle
from dqnrepro.monitor import Monitor
from dqnrepro.observers import LoopObserver
from dqnrepro.pilot import prepare_pilot, time_pilot
from dqnrepro.population import Population
from dqnrepro.state import LoopState
from dqnrepro.train import train_job

SHORT = [
    "budget.env_steps=600",
    "agent.learning_starts=100",
    "agent.train_every=2",
    "eval.every_env_steps=300",
    "eval.episodes=1",
    "checkpoint.every_env_steps=400",
    "logging.mlflow=false",
    "logging.progress=false",
    "num_seeds=2",
]


class Recorder(LoopObserver):
    """Every phase it is told, in order, with what it read (copies: it keeps nothing it was handed)."""

    def __init__(self) -> None:
        self.seen: list[tuple[str, int]] = []

    def on_env_step_start(self, state):
        self.seen.append(("env_step_start", state.env_step))

    def on_env_step_end(self, state, done):
        self.seen.append(("env_step_end", int(done.sum())))

    def on_update_start(self, state):
        self.seen.append(("update_start", state.env_step))

    def on_update_end(self, state, stats):
        self.seen.append(("update_end", state.env_step))

    def on_learning_end(self, state, clock):
        self.seen.append(("learning_end", clock.loop_step))

    def on_evaluation_start(self, state, agents):
        self.seen.append(("evaluation_start", len(agents)))

    def on_evaluation_end(self, state, returns):
        self.seen.append(("evaluation_end", len(returns)))

    def on_checkpoint_start(self, state):
        self.seen.append(("checkpoint_start", state.env_step))

    def on_checkpoint_end(self, state, path):
        self.seen.append(("checkpoint_end", state.env_step))

    def on_iteration_end(self, state, clock):
        self.seen.append(("iteration_end", clock.loop_step))


def _train(tmp_path, name, observers=()):
    overrides = [*SHORT, f"output_dir={tmp_path / name}"]
    job, components = prepare_job(compose_config(overrides), overrides)
    try:
        return train_job(job, components, observers)
    finally:
        for lock in job.locks:
            lock.release()


def test_an_observer_sees_each_phase_in_order_and_changes_nothing(tmp_path):
    recorder = Recorder()
    watched, alone = _train(tmp_path, "watched", [recorder]), _train(tmp_path, "alone")
    for a, b in zip(watched.agents, alone.agents, strict=True):
        np.testing.assert_array_equal(a.episode_returns, b.episode_returns)
        assert a.final_eval_mean == b.final_eval_mean
        for key, tensor in torch.load(a.checkpoint, weights_only=True)["online"].items():
            assert torch.equal(tensor, torch.load(b.checkpoint, weights_only=True)["online"][key]), key
    names = [name for name, _ in recorder.seen]
    assert names.count("env_step_start") == names.count("iteration_end") == 600
    # one iteration: env step, its updates (every second env step from 100 on), learning's end, ...,
    # the iteration's end; the evaluations (300: periodic; 600: the final ones) and checkpoints inside
    order = {"env_step_start": 0, "env_step_end": 1, "update_start": 2, "update_end": 3, "learning_end": 4}
    iteration: list[str] = []
    for name in names:
        iteration.append(name)
        if name != "iteration_end":
            continue
        core = [order[n] for n in iteration if n in order]
        assert core[:2] == [0, 1] and core[-1] == 4 and core == sorted(core), iteration
        rest = iteration[iteration.index("learning_end") + 1 : -1]
        assert all(n.startswith(("evaluation", "checkpoint")) for n in rest), iteration
        iteration = []
    assert names.count("update_end") == (600 - 100) // 2 + 1  # env steps 100, 102, ..., 600
    assert ("evaluation_start", 2) in recorder.seen  # the periodic one, both agents at once
    assert names.count("evaluation_start") == 2 + 2  # periodic at 300 and 600, then each agent's final
    assert ("checkpoint_start", 400) in recorder.seen


def _methods(obj) -> dict[str, object]:
    """The functions an object holds itself (a patched method lands here) or, for a class, in its dict."""
    held = vars(obj) if not isinstance(obj, type) else dict(vars(obj))
    routines = (classmethod, staticmethod, property)
    return {k: v for k, v in held.items() if inspect.isroutine(v) or isinstance(v, routines)}


def test_a_pilot_patches_no_class_and_no_instance(tmp_path):
    """plan=true's pilot, in this process, on a tiny job: it measures through the loop's observers, so
    every method of every class and instance the loop calls is the one it was."""
    overrides = ["num_seeds=2", "budget.env_steps=2000", "agent.learning_starts=500"]
    job, components, settings, shape = prepare_pilot(overrides, tmp_path / "scratch")
    instances = [
        components.envs,
        *components.envs.envs,  # type: ignore[attr-defined]
        components.learner,
        components.replay,
        components.evaluator,
        *components.evaluator.envs,
        job.tracker,
    ]
    classes = {type(o) for o in instances} | {
        PopulationCheckpointer,
        AgentLifecycle,
        Monitor,
        LoopState,
        Population,
    }
    before = {id(o): _methods(o) for o in [*instances, *classes]}
    pilot = json.loads(time_pilot(job, components, settings, shape, 1.0, time.time()))
    assert pilot["timings"]["iterations"] > 20 and pilot["timings"]["updates"] > 0
    assert pilot["timings"]["checkpoint_s"] > 0 and pilot["shape"]["update_starts"] == 500
    for obj in [*instances, *classes]:
        after = _methods(obj)
        assert after.keys() == before[id(obj)].keys(), obj
        assert all(after[k] is v for k, v in before[id(obj)].items()), obj
    assert PopulationCheckpointer.save is PopulationCheckpointer.__dict__["save"]
