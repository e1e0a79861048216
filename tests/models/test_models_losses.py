"""Eq. 1 of the paper on hand-computed examples."""
from __future__ import annotations

import math

import pytest
import torch

from bulletdrive.models.losses import segmentation_loss, weighted_bce_with_logits, weighted_softmax_ce


def _sig(x: float) -> float:
    return 1.0 / (1.0 + math.exp(-x))


def test_weighted_bce_hand_example():
    x = torch.tensor([[[[2.0, -1.0], [0.0, 1.0]]]])
    y = torch.tensor([[[[1.0, 0.0], [0.0, 0.0]]]])
    # P = 1, N = 3: positive weight N/(P+N) = 3/4, negative weight P/(P+N) = 1/4; divided by 4 pixels
    expected = (-(3 / 4) * math.log(_sig(2.0))
                - (1 / 4) * (math.log(1 - _sig(-1.0)) + math.log(1 - _sig(0.0)) + math.log(1 - _sig(1.0)))) / 4
    assert weighted_bce_with_logits(x, y).item() == pytest.approx(expected, rel=1e-6)
    # by hand: (0.75*0.126928 + 0.25*(0.313262 + 0.693147 + 1.313262)) / 4 = 0.168778
    assert expected == pytest.approx(0.168778, abs=1e-6)
    # (B, H, W) targets against (B, 1, H, W) logits
    assert weighted_bce_with_logits(x, y[:, 0]).item() == pytest.approx(expected, rel=1e-6)


def test_weighted_bce_balances_classes_and_is_stable():
    # a batch with no lane pixel has zero negative weight and zero loss
    assert weighted_bce_with_logits(torch.randn(1, 1, 4, 4), torch.zeros(1, 1, 4, 4)).item() == 0.0
    # huge logits do not overflow
    x = torch.tensor([[[[80.0, -80.0]]]])
    y = torch.tensor([[[[0.0, 1.0]]]])
    assert weighted_bce_with_logits(x, y).item() == pytest.approx((0.5 * 80 + 0.5 * 80) / 2, rel=1e-6)


def test_weighted_softmax_hand_example():
    logits = torch.tensor([[[[0.0, 1.0]], [[2.0, -1.0]]]])  # (1, 2 classes, 1, 2)
    y = torch.tensor([[[1, 0]]])
    # pixel 0: class 1, p1 = e^2/(e^0+e^2); pixel 1: class 0, p0 = e^1/(e^1+e^-1). P = N = 1: weights 1/2
    p1 = math.exp(2) / (1 + math.exp(2))
    p0 = math.exp(1) / (math.exp(1) + math.exp(-1))
    expected = (-(1 / 2) * math.log(p1) - (1 / 2) * math.log(p0)) / 2
    assert weighted_softmax_ce(logits, y).item() == pytest.approx(expected, rel=1e-6)
    assert segmentation_loss("softmax", logits, y).item() == pytest.approx(expected, rel=1e-6)


def test_softmax_equals_sigmoid_for_logit_difference():
    """A 2-class softmax with logits (0, x) is a sigmoid of x: both forms of eq. 1 agree."""
    x = torch.randn(2, 1, 5, 7)
    y = (torch.rand(2, 1, 5, 7) > 0.8).float()
    two = torch.cat([torch.zeros_like(x), x], dim=1)
    assert weighted_softmax_ce(two, y[:, 0]).item() == pytest.approx(weighted_bce_with_logits(x, y).item(),
                                                                    rel=1e-5)


def test_prior_correction_recovers_the_calibrated_probability():
    """Minimising eq. 1 for a pixel that is a lane with probability q gives σ(x) = w_pos q / (w_pos q +
    w_neg (1-q)); subtracting log(N/P) from the logit gives q back."""
    from bulletdrive.models.losses import lane_probability, prior_logit_offset

    pf = 0.02  # P/(P+N)
    assert prior_logit_offset(pf) == pytest.approx(math.log(49.0))
    w_pos, w_neg = 1 - pf, pf
    for q in (0.1, 0.5, 0.9):
        # stationary point of w_pos q (-log σ(x)) + w_neg (1-q) (-log(1-σ(x))) over x
        x = torch.tensor(math.log(w_pos * q / (w_neg * (1 - q))), requires_grad=True)
        loss = -w_pos * q * torch.log(torch.sigmoid(x)) - w_neg * (1 - q) * torch.log(1 - torch.sigmoid(x))
        loss.backward()
        assert abs(x.grad.item()) < 1e-6
        p = lane_probability("sigmoid", x.detach().reshape(1, 1, 1, 1), prior_logit_offset(pf))
        assert p.item() == pytest.approx(q, rel=1e-5)
        two = torch.stack([torch.zeros(()), x.detach()]).reshape(1, 2, 1, 1)
        assert lane_probability("softmax", two, prior_logit_offset(pf)).item() == pytest.approx(q, rel=1e-5)
