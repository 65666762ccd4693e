"""C51 (Bellemare, Dabney & Munos 2017, "A Distributional Perspective on Reinforcement Learning"):
each action's return distribution as probabilities over ``num_atoms`` fixed atoms in [v_min, v_max];
the target is the (n-step, discounted) distribution of the next state's best action projected back
onto the atoms (``losses.categorical_projection``), the loss its cross-entropy with the prediction.
Greedy actions maximise the expected value; ``agent.double_dqn`` picks the next action with the online
network (as Rainbow does). Prioritized replay ranks transitions by the cross-entropy (Hessel et al.
2018 use the KL divergence, which differs from it by the target's entropy).

``conf/learner/c51.yaml``. The loss is the learner's own: a non-default ``loss`` group is refused.
"""

from __future__ import annotations

from typing import Any

import torch

from dqnrepro.learners import PopulationLearner, UpdateStats, of_action
from dqnrepro.losses import categorical_projection
from dqnrepro.registry import register
from dqnrepro.replay import Batch


def check_support(num_atoms: int, v_min: float, v_max: float) -> None:
    if int(num_atoms) < 2:
        raise ValueError(f"num_atoms ({num_atoms}) must be >= 2: a distribution needs two atoms at least")
    if not float(v_min) < float(v_max):
        raise ValueError(f"v_min ({v_min}) must be below v_max ({v_max})")


# The support of each conf/learner/ option of C51 and the env family it is for (env ids' prefix): a
# return outside [v_min, v_max] is clipped to its end, so a support from another family (Atari's
# [-10, 10] for CartPole, whose returns reach 100) caps what the agent can value.
SUPPORTS = {
    "c51": ("ALE/", (-10.0, 10.0)),  # clipped rewards (Bellemare et al. 2017)
    "c51_minatar": ("MinAtar/", (-100.0, 100.0)),
    "c51_cartpole": ("CartPole-", (0.0, 100.0)),  # +1 per step, gamma 0.99: returns in [0, 100]
}


def support_advice(env_id: str, v_min: float, v_max: float) -> str | None:
    """A warning when the support is another env family's option's, naming the option that fits
    (None when it fits, or when it is the user's own choice of bounds)."""
    chosen = next((name for name, (_, bounds) in SUPPORTS.items() if bounds == (v_min, v_max)), None)
    if chosen is None or env_id.startswith(SUPPORTS[chosen][0]):
        return None
    fitting = next((name for name, (prefix, _) in SUPPORTS.items() if env_id.startswith(prefix)), None)
    what = (
        f"learner {chosen}'s support [{v_min:g}, {v_max:g}] is for {SUPPORTS[chosen][0]} envs, not {env_id}"
    )
    if fitting is not None:
        lo, hi = SUPPORTS[fitting][1]
        return f"{what}: choose learner={fitting} ([{lo:g}, {hi:g}]), or set learner.v_min and learner.v_max"
    return f"{what}: set learner.v_min and learner.v_max to the range of {env_id}'s discounted returns"


@register("learner")
class C51Learner(PopulationLearner):
    """Categorical distributional Q-learning for a population (network outputs: logits ``[K, B, A, N]``)."""

    OWN_LOSS = "cross-entropy"

    def __init__(
        self, *, num_atoms: int = 51, v_min: float = -10.0, v_max: float = 10.0, **shared: Any
    ) -> None:
        check_support(num_atoms, v_min, v_max)
        super().__init__(**shared)
        self.support = torch.linspace(
            float(v_min), float(v_max), int(num_atoms), device=self.flat_online.device
        )

    @classmethod
    def network_settings(cls, **settings: Any) -> dict[str, int]:
        num_atoms = settings.get("num_atoms", 51)
        check_support(num_atoms, settings.get("v_min", -10.0), settings.get("v_max", 10.0))
        return {"atoms": int(num_atoms)}

    @classmethod
    def settings_advice(cls, env_id: str, **settings: Any) -> str | None:
        """What the build warns about: a support from another env family (``support_advice``)."""
        return support_advice(env_id, float(settings.get("v_min", -10.0)), float(settings.get("v_max", 10.0)))

    def q_values(self, outputs: torch.Tensor) -> torch.Tensor:
        return (outputs.softmax(dim=-1) * self.support).sum(dim=-1)

    def target_distribution(self, batch: Batch) -> torch.Tensor:
        """[K, B, N]: the projected distribution of r + discount * Z(s', a*)."""
        with torch.no_grad():
            probs_t = self.target(batch.next_obs).softmax(dim=-1)  # [K, B, A, N]
            if self.double_dqn:
                selector = self.q_values(self.online(batch.next_obs))
            else:
                selector = (probs_t * self.support).sum(dim=-1)
            best = selector.argmax(dim=-1)  # [K, B]
            probs_best = of_action(probs_t, best)
            return categorical_projection(
                self.support, probs_best, batch.reward, self.bootstrap_discount(batch)
            )

    def compute_grads(self, batch: Batch) -> UpdateStats:
        target = self.target_distribution(batch)
        log_probs = of_action(self.online(batch.obs), batch.action).log_softmax(dim=-1)  # [K, B, N]
        cross_entropy = -(target * log_probs).sum(dim=-1)  # [K, B]
        weighted = cross_entropy * batch.weights if batch.weights is not None else cross_entropy
        per_agent_loss = weighted.mean(dim=-1)
        self.apply_gradient(per_agent_loss)
        with torch.no_grad():
            probs = log_probs.exp()
            q_mean = (probs * self.support).sum(dim=-1).mean(dim=-1)
            entropy = -(probs * log_probs).sum(dim=-1).mean(dim=-1)  # of the predicted distribution
        priority = cross_entropy.detach() if batch.weights is not None else None
        return UpdateStats(per_agent_loss.detach(), q_mean, priority, {"entropy": entropy})
