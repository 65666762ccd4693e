"""Estimators of the report, with rliable's definitions (Agarwal et al. 2021) and scipy's bootstrap.

- IQM: mean of the middle 50% of runs (scipy.stats.trim_mean(x, 0.25)).
- Interval estimates: percentile bootstrap over runs, 95%; one task (one environment) makes the
  stratified bootstrap a plain bootstrap over seeds. 50,000 resamples for point metrics and the
  probability of improvement, 2,000 for performance profiles and learning-curve bands (rliable's
  defaults); every call draws from its own generator seeded with ``RANDOM_STATE``, so a report is
  reproducible to the last digit.
- Probability of improvement P(X > Y): Mann-Whitney U / (n_x n_y), ties counted 1/2.
- Performance profile: share of runs with score >= tau.
- Solve counts: Wilson score interval for a binomial proportion (scipy.stats.binomtest), which, unlike
  the bootstrap, is not degenerate at 0/n or n/n: 19/20 solved is 76-99%, not "95%".

rliable itself is not used: its 1.2 release needs arch < 8, whose 7.x fails to import under pandas 3,
and its bootstrap draws from NumPy's global generator whatever random_state it is given.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pandas as pd
from scipy import stats

CONFIDENCE = 0.95
RANDOM_STATE = 0
REPS_POINT = 50_000
REPS_CURVE = 2_000
MOVING_AVERAGE = 100  # episodes, as the paper's learning curves


def iqm(x: np.ndarray, axis: int = -1) -> np.ndarray:
    return stats.trim_mean(x, 0.25, axis=axis)


def bootstrap_ci(
    samples: tuple[np.ndarray, ...],
    statistic: Callable[..., np.ndarray],
    reps: int = REPS_POINT,
    paired: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """Percentile bootstrap interval of a vectorised ``statistic(*samples, axis=-1)`` (resampling runs
    along axis 0 of each sample). One run gives no interval (NaN); identical runs a zero-width one."""
    point = np.asarray(statistic(*[np.moveaxis(s, 0, -1) for s in samples], axis=-1), dtype=float)
    if min(len(s) for s in samples) < 2:
        return np.full_like(point, np.nan), np.full_like(point, np.nan)
    if all(np.ptp(s, axis=0).max() == 0 for s in samples):
        return point.copy(), point.copy()
    res = stats.bootstrap(
        samples,
        statistic,
        n_resamples=reps,
        confidence_level=CONFIDENCE,
        method="percentile",
        axis=0,
        vectorized=True,
        paired=paired,
        batch=max(1, 20_000_000 // max(1, sum(s.size for s in samples))),
        rng=np.random.default_rng(RANDOM_STATE),
    )
    low, high = np.asarray(res.confidence_interval.low), np.asarray(res.confidence_interval.high)
    # A statistic whose resamples are all equal (e.g. every resample's IQM is 500) gives NaN bounds.
    return np.where(np.isnan(low), point, low), np.where(np.isnan(high), point, high)


def mean(x: np.ndarray, axis: int = -1) -> np.ndarray:
    return np.asarray(np.mean(x, axis=axis))


def _median(x: np.ndarray, axis: int = -1) -> np.ndarray:
    return np.asarray(np.median(x, axis=axis))


AGGREGATES: dict[str, Callable[..., np.ndarray]] = {"IQM": iqm, "mean": mean, "median": _median}


def aggregate_estimates(scores: np.ndarray) -> pd.DataFrame:
    """IQM, mean and median of one variant's per-run scores, each with its 95% bootstrap CI."""
    rows = []
    for name, fn in AGGREGATES.items():
        low, high = bootstrap_ci((scores,), fn)
        rows.append({"metric": name, "estimate": float(fn(scores)), "low": float(low), "high": float(high)})
    return pd.DataFrame(rows)


def probability_of_improvement(x: np.ndarray, y: np.ndarray, axis: int = -1) -> np.ndarray:
    """P(X > Y) over all pairs of runs, ties 1/2 (= Mann-Whitney U / (n_x n_y))."""
    a, b = np.moveaxis(x, axis, -1)[..., :, None], np.moveaxis(y, axis, -1)[..., None, :]
    return (a > b).mean(axis=(-2, -1)) + 0.5 * (a == b).mean(axis=(-2, -1))


def improvement_table(final: dict[str, np.ndarray]) -> pd.DataFrame:
    """P(row > column) with its CI for every ordered pair of variants (runs resampled independently)."""
    rows = []
    for x_name, x in final.items():
        for y_name, y in final.items():
            if x_name == y_name:
                continue
            low, high = bootstrap_ci((x, y), probability_of_improvement)
            rows.append(
                {
                    "X": x_name,
                    "Y": y_name,
                    "P(X > Y)": float(probability_of_improvement(x, y)),
                    "low": float(low),
                    "high": float(high),
                }
            )
    return pd.DataFrame(rows, columns=["X", "Y", "P(X > Y)", "low", "high"])


def performance_profile(scores: np.ndarray, taus: np.ndarray) -> pd.DataFrame:
    """Share of runs with score >= tau, for each tau, with its 95% bootstrap band."""

    def profile(s: np.ndarray, axis: int = -1) -> np.ndarray:
        s = np.moveaxis(s, axis, -1)
        return (s[None, ...] >= taus.reshape(-1, *([1] * s.ndim))).mean(axis=-1)

    low, high = bootstrap_ci((scores,), profile, reps=REPS_CURVE)
    return pd.DataFrame({"tau": taus, "fraction": profile(scores), "low": low, "high": high})


def moving_average(scores: np.ndarray, window: int = MOVING_AVERAGE) -> np.ndarray:
    """Trailing mean over the last ``window`` episodes (fewer at the start), as the paper draws it."""
    return pd.Series(scores).rolling(window, min_periods=1).mean().to_numpy()


def learning_curve_band(curves: np.ndarray) -> pd.DataFrame:
    """Mean over runs of ``curves`` [runs, episodes] with a 95% bootstrap band across runs."""
    low, high = bootstrap_ci((curves,), mean, reps=REPS_CURVE)
    return pd.DataFrame(
        {"episode": np.arange(curves.shape[1]), "mean": curves.mean(axis=0), "low": low, "high": high}
    )


def wilson_interval(successes: int, trials: int) -> tuple[float, float]:
    """95% Wilson score interval of a proportion ``successes / trials`` (NaN for no trials)."""
    if trials == 0:
        return float("nan"), float("nan")
    ci = stats.binomtest(successes, trials).proportion_ci(confidence_level=CONFIDENCE, method="wilson")
    return float(ci.low), float(ci.high)


def curve_at_env_steps(scores: np.ndarray, env_steps: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """A run's 100-episode moving average as a function of env steps: at env step t, the average of
    the episodes that ended by t (the curve by episode, re-indexed by the env step each ended at);
    NaN before the first episode ended."""
    scores, env_steps = np.asarray(scores, dtype=float), np.asarray(env_steps, dtype=float)
    last_ended = np.searchsorted(env_steps, grid, side="right") - 1
    averages = moving_average(scores)
    return np.where(last_ended >= 0, averages[np.maximum(last_ended, 0)], np.nan)


def env_step_curve_band(runs: list[tuple[np.ndarray, np.ndarray, float]], points: int = 200) -> pd.DataFrame:
    """Mean over runs of ``curve_at_env_steps`` with a 95% bootstrap band, on ``points`` env steps from
    the latest first episode's end to the shortest run's total env steps, so every run has a value at
    every point. ``runs``: (scores, env steps at which each episode ended, the run's total env steps).
    Empty when a run lacks its episodes' env steps."""
    if not runs or any(np.isnan(steps).any() or not total > 0 for _, steps, total in runs):
        return pd.DataFrame(columns=["env_step", "mean", "low", "high"])
    start = max(float(steps[0]) for _, steps, _ in runs)
    end = min(max(float(total), float(steps[-1])) for _, steps, total in runs)
    grid = np.linspace(start, max(start, end), points)
    curves = np.stack([curve_at_env_steps(scores, steps, grid) for scores, steps, _ in runs])
    low, high = bootstrap_ci((curves,), mean, reps=REPS_CURVE)
    return pd.DataFrame({"env_step": grid, "mean": curves.mean(axis=0), "low": low, "high": high})


def steps_to_average(
    scores: np.ndarray, env_steps: np.ndarray, threshold: float, window: int = MOVING_AVERAGE
) -> float:
    """The env step at which the mean of the last ``window`` episodes first reached ``threshold``
    (Gymnasium's "solved": CartPole's 475 over 100 consecutive episodes); NaN if it never did or the
    run did not log its episodes' env steps. Unlike a final evaluation it does not saturate: of two
    runs that both end at 500, the one that got there sooner has the smaller number."""
    scores, env_steps = np.asarray(scores, dtype=float), np.asarray(env_steps, dtype=float)
    if scores.size < window or np.isnan(threshold):
        return float("nan")
    averages = pd.Series(scores).rolling(window).mean().to_numpy()
    reached = np.flatnonzero(averages >= threshold)
    return float(env_steps[reached[0]]) if reached.size else float("nan")


def curve_area(scores: np.ndarray, env_steps: np.ndarray, total_steps: float) -> float:
    """The area under a run's learning curve per env step: the curve at env step t is the return of
    the last episode that ended by t (0 before the first), averaged over the run's ``total_steps``.
    It does not saturate: of two runs that end at 500, the one that got there sooner scores higher.
    NaN when the run did not log its episodes' env steps."""
    scores, env_steps = np.asarray(scores, dtype=float), np.asarray(env_steps, dtype=float)
    if scores.size == 0 or np.isnan(env_steps).any() or not total_steps > 0:
        return float("nan")
    held = np.diff(np.append(env_steps, max(float(total_steps), env_steps[-1])))  # steps each return holds
    return float((scores * held).sum() / total_steps)


def run_summary(
    scores: np.ndarray,
    success_score: float,
    env_steps: np.ndarray | None = None,
    solved_score: float = float("nan"),
    total_steps: float = float("nan"),
) -> dict[str, float]:
    """Per run (the paper's per-round figures): success rate, mean score, first episode at the
    success score (NaN if never), mean of the last 100 episodes; and the env steps until the
    100-episode average first reached ``solved_score`` (NaN if never) and the learning curve's area
    per env step over ``total_steps`` (``curve_area``)."""
    scores = np.asarray(scores, dtype=float)
    success = scores >= success_score
    steps = np.full(scores.shape, np.nan) if env_steps is None else env_steps
    return {
        "steps_to_solved_average": steps_to_average(scores, steps, solved_score),
        "curve_area": curve_area(scores, steps, total_steps),
        "episodes": float(scores.size),
        "success_rate": float(success.mean()),
        "mean_score": float(scores.mean()),
        "first_success_episode": float(np.argmax(success)) if success.any() else float("nan"),
        "last100_mean": float(scores[-100:].mean()),
    }


def median_first_success(first: np.ndarray) -> float:
    """Median over runs of the first successful episode; a run that never succeeded counts as later
    than any (so the median is infinite when half the runs or more never succeeded)."""
    return float(np.median(np.where(np.isnan(first), np.inf, first)))
