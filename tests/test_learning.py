"""Learning itself: real CartPole-v1 trainings with fixed seeds reach a greedy evaluation of >= 475 (the
distributional learners, on a shorter budget, well above a random policy); Acrobot swings up."""

import pytest

from conftest import SMALL_DISTRIBUTIONAL
from dqnrepro.train import report

SOLVED = 475  # Gymnasium's reward_threshold for CartPole-v1


@pytest.mark.slow
def test_the_cartpole_preset_solves_seeds_trained_together_and_stops_when_solved(train, client):
    # The usage line's preset, as `make train` runs it, on four seeds no search or check used, as one
    # population: each agent stops at its first periodic greedy eval >= 475, then its final greedy eval
    # (10 fresh episodes) decides "solved". The preset solved 6/6 search and 20/20 check seeds here; a
    # CPU with other kernels changes each seed's luck, so one miss in four is allowed, never a collapse.
    result = train(["+experiment=cartpole", "seed=700", "num_seeds=4"])
    solved = [a for a in result.agents if a.final_eval_mean >= SOLVED]
    assert len(solved) >= 3, [(a.seed, a.final_eval_mean) for a in result.agents]
    for agent in result.agents:
        assert agent.final_eval_mean >= 200, (agent.seed, agent.final_eval_mean)  # a random policy: ~22
        summary = client.get_run(agent.run_id).data.metrics
        assert summary["summary/solved"] == float(agent.final_eval_mean >= SOLVED)
        # the first ten episodes come before learning starts, at epsilon near 1: ~22 steps, a random policy's
        assert agent.summary["last100_mean"] > 2 * agent.episode_returns[:10].mean()
    for agent in solved:  # stopped early, at a periodic evaluation, not at the 50k budget
        assert agent.summary["env_steps"] < 50_000
        assert agent.summary["time_to_solve_env_steps"] == agent.summary["env_steps"]
    # what `make train` prints last: solved or not against the env's threshold, with the time it took
    last = report(result).splitlines()[-1]
    assert last.startswith(
        f"CartPole-v1: {'SOLVED' if len(solved) == 4 else 'NOT SOLVED'}, {len(solved)}/4 seeds solved"
    )
    assert f"in {result.wall_time_s:.1f} s" in last


@pytest.mark.slow
def test_boltzmann_exploration_learns_cartpole_and_logs_its_temperature(train, client):
    # the usage line's preset with exploration=boltzmann (softmax of C51's mean Q over a temperature from
    # 1 to 0.05 in 10k env steps): seeds 700-702 solved 3/3 here, in 8 s; one miss is allowed
    result = train(["+experiment=cartpole", "exploration=boltzmann", "seed=700", "num_seeds=3"])
    solved = [a for a in result.agents if a.final_eval_mean >= SOLVED]
    assert len(solved) >= 2, [(a.seed, a.final_eval_mean) for a in result.agents]
    for agent in result.agents:
        temperature = client.get_metric_history(agent.run_id, "train/temperature")
        for point in temperature[:3]:  # the iteration's value, taken before its eight env steps
            assert point.value == pytest.approx(1.0 - 0.95 * (point.step - 8) / 10_000)
        assert temperature[-1].value == pytest.approx(0.05) or agent.summary["env_steps"] < 10_008
        assert not client.get_metric_history(agent.run_id, "train/epsilon")


@pytest.mark.slow
@pytest.mark.parametrize("name", SMALL_DISTRIBUTIONAL)
def test_each_distributional_learner_learns_cartpole(train, name):
    # the cartpole preset (eight envs, an update per eight env steps) with the learner switched, on 12k
    # env steps (seed 0 here: 303.0 for c51, 247.9 for qr, 169.8 for iqn): a random policy lasts ~22 steps
    result = train(["+experiment=cartpole", *SMALL_DISTRIBUTIONAL[name], "budget.env_steps=12000", "seed=0"])
    agent = result.agents[0]
    assert agent.final_eval_mean >= 100, agent.final_eval_mean
    assert agent.summary["last100_mean"] > 2 * agent.episode_returns[:10].mean()


@pytest.mark.slow
def test_acrobot_learns_to_swing_up(train):
    # the acrobot preset on a tenth of its budget, its epsilon decay cut to 5k env steps in proportion (half
    # the run, as 12k of a 20k run was). Random play times out at the 500-step limit (return -500; the
    # first five episodes, at epsilon near 1); a net that never learns is no random policy: with
    # optimizer.lr=1e-12 seed 0 ends at a greedy -347.1 and training's last 100 episodes at -354.9
    result = train(
        ["+experiment=acrobot", "budget.env_steps=10000", "exploration.decay_steps=5000", "seed=0"]
    )
    agent = result.agents[0]
    # seed 0 (the fixed seed as before, not chosen) ends at -108.9, last 100 at -212.0: most greedy episodes
    # swing up in ~100 steps. Seeds 1-3 at this budget: -388.1, -90.5, -428.0 greedy, last 100 -279 to -261
    assert agent.final_eval_mean >= -250, agent.final_eval_mean
    assert agent.summary["last100_mean"] >= -300, agent.summary["last100_mean"]
    assert agent.summary["last100_mean"] > agent.episode_returns[:5].mean() + 100


def test_a_stop_needs_its_policy_to_reach_the_bar_again_on_fresh_episodes(train, client):
    """budget.confirm_episodes: a periodic evaluation at the bar stops an agent only if the same policy
    reaches the bar again over that many fresh episodes (logged as eval/confirm_mean at that step);
    otherwise it trains on. A low bar and noisy evaluations on CartPole, so that both happen among eight
    agents."""
    bar, budget = 60, 6_000
    result = train(
        [
            "+experiment=cartpole",
            "seed=40",
            "num_seeds=8",
            f"budget.env_steps={budget}",
            f"budget.stop_score={bar}",
            "budget.confirm_episodes=10",
            "eval.every_env_steps=250",
            "eval.episodes=2",
            "eval.epsilon=0.5",  # noisy episodes: a two-episode mean at the bar is often luck
        ]
    )
    confirmed = unconfirmed = 0
    for agent in result.agents:
        history = sorted(
            client.get_metric_history(agent.run_id, "eval/return_mean"), key=lambda m: m.timestamp
        )
        evals: dict[int, float] = {}
        for m in history:  # the periodic evaluation of each step (at the stop, the final one follows it)
            evals.setdefault(m.step, m.value)
        confirms = {m.step: m.value for m in client.get_metric_history(agent.run_id, "eval/confirm_mean")}
        stop = agent.summary["env_steps"]
        # a confirmation comes only after a periodic evaluation at the bar, at the same step
        assert all(step in evals and evals[step] >= bar for step in confirms), (agent.seed, evals, confirms)
        for step, value in confirms.items():
            if value >= bar:  # confirmed: the agent stopped there
                assert step == stop, (agent.seed, step, stop)
                confirmed += 1
            else:  # not confirmed: it trained on, and was evaluated again later
                assert step < stop and max(evals) > step, (agent.seed, step, stop)
                unconfirmed += 1
        if stop < budget:
            assert confirms.get(stop, -1) >= bar  # no stop without its confirmation
    assert confirmed >= 1 and unconfirmed >= 1, (confirmed, unconfirmed)
