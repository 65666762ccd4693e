"""Each agent's own clock, worked by hand: which rows a period is due for, which reached N, by agent."""

from __future__ import annotations

import numpy as np
import pytest

from dqnrepro.clocks import EVERY_ROW, NO_ROW, Clock, Rows
from dqnrepro.population import Population


def test_rows_that_began_together_answer_as_one_and_select_every_row_or_none():
    clock = Clock.of_rows([8, 8, 8])
    assert clock.due(4).every and not clock.due(3)
    assert clock.reached(8).every and not clock.reached(9)
    assert clock.row(2) == 8 and clock.agent(1) == 8
    assert clock.per_row(lambda t: t * 0.5) == [4.0, 4.0, 4.0]
    assert clock.any_agent_reached(8) and not clock.any_agent_reached(9)


def test_rows_on_their_own_clocks_select_the_rows_that_are_due():
    # loop step 10; row 0's agent began with the loop, row 1's at loop step 4, row 2's at loop step 6
    clock = Clock(10, np.array([0, 4, 6]), np.array([0, 1, 2]), rows_agree=False, agents_agree=False)
    assert clock.rows().tolist() == [10, 6, 4]
    assert clock.due(2).every
    assert clock.due(5).index.tolist() == [0]
    assert clock.due(3).index.tolist() == [1]
    assert not clock.due(7)
    assert clock.reached(5).index.tolist() == [0, 1]
    assert (clock.due(2) & clock.reached(5)).index.tolist() == [0, 1]
    assert not (clock.due(3) & clock.reached(7))
    assert clock.per_row(lambda t: t) == [10, 6, 4]
    assert [clock.agent(k) for k in range(3)] == [10, 6, 4]
    assert clock.agents_reached(6).tolist() == [True, True, False]


def test_rows_may_hold_agents_in_any_order_and_a_queued_agent_counts_from_the_loop():
    # agent 2 sits in row 0 (it took that row at loop step 6), agent 1 in row 1; agent 0 is done,
    # agent 3 is still queued
    clock = Clock(10, np.array([0, 0, 6, -1]), np.array([2, 1]), rows_agree=False, agents_agree=False)
    assert clock.rows().tolist() == [4, 10]
    assert clock.due(4).index.tolist() == [0]
    assert clock.agents().tolist() == [10, 10, 4, 10]


def test_several_env_steps_per_iteration_count_a_period_due_when_it_is_crossed():
    # four env steps per iteration: from 6 to 10 the count passes 8 (period 4 and 8) but not 12 or 16
    clock = Clock(10, np.array([0]), np.array([0]), True, True, advanced=4)
    assert clock.due(4).every and clock.due(8).every and clock.due(5).every
    assert clock.due(3)  # 9 lies in (6, 10]
    assert not clock.due(11) and not clock.due(16)


def test_rows_combine_as_sets():
    some = Rows(np.array([0, 2]))
    assert (EVERY_ROW & some).index.tolist() == [0, 2] and (some & EVERY_ROW) is some
    assert not (NO_ROW & EVERY_ROW) and not (some & NO_ROW)
    assert (some & Rows(np.array([2, 3]))).index.tolist() == [2]
    assert not (some & Rows(np.array([1])))
    assert Rows.where(np.array([True, True])).every and not Rows.where(np.array([False, False]))


def test_a_clock_handed_out_keeps_its_moment_when_a_queued_seed_takes_a_row():
    rngs = [np.random.default_rng(s) for s in range(3)]
    population = Population([0, 1, 2], rngs, n_actions=2, device="cpu", rows=2)  # type: ignore[arg-type]
    before = population.clock(5)
    assert before.due(5).every and before.agent(1) == 5
    population.retire(0)
    population.enter(2, row=0, env_step=5)
    after = population.clock(7)
    assert after.rows().tolist() == [2, 7] and after.agent(2) == 2 and after.agent(1) == 7
    assert before.rows().tolist() == [5, 5] and before.agent(2) == 5  # unchanged


def test_cpu_share_splits_each_stretch_among_the_agents_active_in_it():
    from dqnrepro.costs import CpuShare

    readings = iter([10.0, 13.0, 15.0, 19.0, 20.0, 20.0])  # the job's CPU seconds at each charge
    share = CpuShare(3, cpu_seconds=lambda: next(readings))
    share.charge(np.array([True, True, False]))  # 3 s between two agents
    share.charge(np.array([True, False, False]))  # 2 s, agent 0 alone
    assert share.core_s.tolist() == [3.5, 1.5, 0.0]
    share.start(1)  # a refilled row's agent starts from nothing
    share.charge(np.array([True, True, True]))  # 4 s among three
    assert share.core_s.tolist() == pytest.approx([3.5 + 4 / 3, 4 / 3, 4 / 3])
    saved = share.state_dict()
    share.load_state_dict(saved)  # a resume: what was charged stays, the time before it is not charged again
    share.charge(np.array([False, False, True]))  # 20 - 20 = 0 s since the load
    assert share.core_s.tolist() == pytest.approx([3.5 + 4 / 3, 4 / 3, 4 / 3])
