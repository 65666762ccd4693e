"""The registry's declared settings: a component's keys read from its signature, ``**kwargs`` followed up
its base classes (the learner pattern), so a learner's keys are type-checked like any component's."""

from __future__ import annotations

import inspect
from typing import Any

import pytest

from conftest import compose_config
from dqnrepro.collection import collector_of
from dqnrepro.collectors import ReplayCollector, RolloutCollector
from dqnrepro.config import ConfigError, build, validate
from dqnrepro.learners.qr import QRLearner
from dqnrepro.registry import declared_settings, register, registered_name
from dqnrepro.replay import UniformReplay


class Base:
    def __init__(self, *, gamma: float, steps: int = 3) -> None:
        self.gamma, self.steps = gamma, steps


class Middle(Base):
    def __init__(self, *, steps: int = 7, width: float = 0.5, **shared: Any) -> None:
        super().__init__(steps=steps, **shared)


class Leaf(Middle):
    def __init__(self, *, name: str = "leaf", **shared: Any) -> None:
        super().__init__(**shared)


class NoBaseInit:
    def __init__(self, size: int = 1, **rest: Any) -> None:
        self.size = size


def open_function(lr: float = 0.1, **options: Any) -> None: ...


def test_kwargs_are_followed_up_the_bases_to_a_closed_list():
    settings, closed = declared_settings(Leaf)
    assert closed
    assert sorted(settings) == ["gamma", "name", "steps", "width"]
    assert settings["name"].hint is str and settings["width"].hint is float
    steps, gamma = settings["steps"], settings["gamma"]
    assert steps.default == 7 and steps.declared_by == "Middle.__init__"  # the nearest declaration wins
    assert gamma.default is inspect.Parameter.empty and gamma.declared_by == "Base.__init__"


def test_a_class_whose_kwargs_reach_object_takes_only_its_own():
    settings, closed = declared_settings(NoBaseInit)
    assert closed and list(settings) == ["size"]


def test_a_function_with_kwargs_is_open():
    settings, closed = declared_settings(open_function)
    assert not closed and list(settings) == ["lr"] and settings["lr"].hint is float


def test_a_real_learners_keys_are_its_own_and_its_bases():
    settings, closed = declared_settings(QRLearner)
    assert closed
    assert {"num_quantiles", "kappa", "gamma", "double_dqn", "network"} <= set(settings)
    assert settings["kappa"].hint is float and settings["num_quantiles"].hint is int


@register("exploration")
class ScheduleOnly:
    """An action rule that forgot ``select`` (and its labels): registered, composed, refused when built."""

    def __init__(self, value: float = 0.1) -> None:
        self.value = value

    def schedule(self, env_step: int) -> float:
        return self.value


def test_a_component_that_breaks_its_familys_interface_is_refused_when_built():
    cfg = compose_config([])
    cfg.exploration = {"_target_": registered_name(ScheduleOnly), "value": 0.2}
    with pytest.raises(
        ConfigError,
        match=r"does not keep the exploration family's interface.*lacks logged_as, select, shown_as",
    ):
        build(cfg, "exploration")
    cfg.exploration = {"_target_": "dqnrepro.exploration.ConstantEpsilon", "value": 0.2}
    assert build(cfg, "exploration").schedule(10) == 0.2  # the project's own keep it


@register("replay")
class ReplayOfMyOwn(UniformReplay):
    """A researcher's replay memory: a subclass inherits its collector (the replay schedule)."""


@register("replay")
class StoreWithoutCollector:
    """A store class that forgot to say what learns from it."""

    def __init__(self, capacity: int = 10) -> None:
        self.capacity = capacity


def test_the_store_class_a_config_names_chooses_its_collector_and_one_that_declares_none_is_refused():
    cfg = compose_config([])
    cfg.replay = {"_target_": registered_name(ReplayOfMyOwn), "capacity": 100}
    assert collector_of(cfg.replay._target_) is ReplayCollector
    assert collector_of("dqnrepro.rollout.RolloutStore") is RolloutCollector
    with pytest.raises(
        ConfigError, match=r"replay._target_ \(.*StoreWithoutCollector\) declares no collector"
    ):
        collector_of(registered_name(StoreWithoutCollector))
    cfg.replay = {"_target_": registered_name(StoreWithoutCollector), "capacity": 10}
    with pytest.raises(ConfigError, match="declares no collector"):
        validate(cfg)  # refused by the config's checks, before anything is built
