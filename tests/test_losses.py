"""TD targets and losses against hand-worked numbers."""

import pytest
import torch

from dqnrepro.losses import HuberLoss, MSELoss, discount, double_q_learning_target, q_learning_target

# Three transitions: an ordinary one, one that terminated (pole fell), one truncated by the time limit.
R_T = torch.tensor([1.0, 1.0, 1.0])
TERMINATED = torch.tensor([False, True, False])
TRUNCATED = torch.tensor([False, False, True])
Q_T_TARGET = torch.tensor([[2.0, 3.0], [4.0, 1.0], [5.0, 6.0]])
Q_T_ONLINE = torch.tensor([[9.0, 0.0], [0.0, 9.0], [9.0, 0.0]])


def test_discount_bootstraps_on_truncation_but_not_on_termination():
    assert discount(0.9, TERMINATED, TRUNCATED).tolist() == pytest.approx([0.9, 0.0, 0.9])


def test_discount_treating_truncation_as_terminal_like_the_paper():
    d = discount(0.9, TERMINATED, TRUNCATED, bootstrap_on_truncation=False)
    assert d.tolist() == pytest.approx([0.9, 0.0, 0.0])


def test_q_learning_target_hand_worked():
    d = discount(0.9, TERMINATED, TRUNCATED)
    # 1 + 0.9 * 3 = 3.7; terminated: 1; truncated: 1 + 0.9 * 6 = 6.4
    assert q_learning_target(R_T, d, Q_T_TARGET).tolist() == pytest.approx([3.7, 1.0, 6.4])
    d_paper = discount(0.9, TERMINATED, TRUNCATED, bootstrap_on_truncation=False)
    assert q_learning_target(R_T, d_paper, Q_T_TARGET).tolist() == pytest.approx([3.7, 1.0, 1.0])


def test_double_dqn_target_uses_online_argmax_and_target_value():
    d = discount(0.9, TERMINATED, TRUNCATED)
    # online argmax: 0, 1, 0 -> target values 2, 1, 5 -> 1 + 0.9 * 2 = 2.8; 1 (terminated); 1 + 0.9 * 5 = 5.5
    out = double_q_learning_target(R_T, d, Q_T_TARGET, Q_T_ONLINE)
    assert out.tolist() == pytest.approx([2.8, 1.0, 5.5])


def test_targets_keep_a_leading_agent_axis_and_check_shapes():
    d = discount(0.9, TERMINATED, TRUNCATED)
    stacked = q_learning_target(
        torch.stack([R_T, R_T]), torch.stack([d, d]), torch.stack([Q_T_TARGET, Q_T_TARGET])
    )
    assert stacked.shape == (2, 3)
    with pytest.raises(ValueError, match="shape mismatch"):
        q_learning_target(R_T, d, Q_T_TARGET[:2])


def test_huber_and_mse_hand_worked():
    q = torch.tensor([0.0, 0.0, 0.0])
    target = torch.tensor([0.5, 2.0, -3.0])
    # huber(delta=1): 0.5 * 0.25 = 0.125; |2| - 0.5 = 1.5; |3| - 0.5 = 2.5
    assert HuberLoss(1.0)(q, target).tolist() == pytest.approx([0.125, 1.5, 2.5])
    assert MSELoss()(q, target).tolist() == pytest.approx([0.25, 4.0, 9.0])
    with pytest.raises(ValueError, match="delta"):
        HuberLoss(0.0)
