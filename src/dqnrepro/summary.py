"""Per-agent summary of a training run, from its episode returns (the paper's per-round figures)."""

from __future__ import annotations

import numpy as np


def episode_summary(returns: np.ndarray, success_score: float) -> dict[str, float]:
    """success_rate: share of episodes with return >= success_score (CartPole: 500, its maximum);
    first_success_episode: 0-based index of the first such episode (absent if none);
    last100_mean: mean return of the last 100 episodes (fewer if the run was shorter)."""
    returns = np.asarray(returns, dtype=np.float64)
    if returns.size == 0:
        return {"episodes": 0.0}
    success = returns >= success_score
    out = {
        "episodes": float(returns.size),
        "success_rate": float(success.mean()),
        "mean_score": float(returns.mean()),
        "last100_mean": float(returns[-100:].mean()),
        "reached_success": float(success.any()),
    }
    if success.any():
        out["first_success_episode"] = float(np.argmax(success))
    return out


def iqm(values: np.ndarray) -> float:
    """Interquartile mean: the mean of the middle 50% (rliable's IQM, scipy's trim_mean(x, 0.25))."""
    x = np.sort(np.asarray(values, dtype=np.float64).ravel())
    if x.size == 0:
        return float("nan")
    cut = int(0.25 * x.size)
    return float(x[cut : x.size - cut].mean())
