"""The paper's weighted cross entropy (eq. 1, after Wang et al. 2017).

With P positive (lane) and N negative pixels in the batch, and per-pixel logit x:

    L = -(N/(P+N)) Σ_{y=1} log σ(x) - (P/(P+N)) Σ_{y=0} log(1 - σ(x))

Each class is weighted by the other class's share, so the rare lane pixels weigh as much in total as the
background. Normalisation (our choice; the paper leaves it open): the sum is divided by the number of
pixels P+N, so the loss is a per-pixel mean whose scale does not depend on batch or image size; for a
batch with no positive pixel (P = 0) the negative weight is 0 and so is the loss. For the 2-class softmax
UNet the same weights multiply the softmax cross entropy of each pixel's true class.
"""
from __future__ import annotations

import math

import torch
import torch.nn.functional as F


def class_weights(target: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(w_pos, w_neg) = (N/(P+N), P/(P+N)) for a 0/1 ``target`` of any shape; as tensors (no gradient)."""
    t = target.detach().float()
    total = torch.tensor(float(t.numel()), device=t.device)
    pos = t.sum()
    return (total - pos) / total, pos / total


def weighted_bce_with_logits(logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Eq. 1 for a sigmoid output: ``logits`` (B, 1, H, W) or (B, H, W), ``target`` 0/1 of the same shape
    (or (B, H, W) for (B, 1, H, W) logits). Returns a scalar: the eq.-1 sum divided by P+N."""
    if logits.dim() == 4 and target.dim() == 3:
        target = target.unsqueeze(1)
    target = target.to(logits.dtype)
    w_pos, w_neg = class_weights(target)
    # log σ(x) = -softplus(-x), log(1-σ(x)) = -softplus(x): numerically stable for large |x|
    loss = w_pos * target * F.softplus(-logits) + w_neg * (1 - target) * F.softplus(logits)
    return loss.sum() / target.numel()


def weighted_softmax_ce(logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Eq. 1's weights on the 2-class softmax cross entropy: ``logits`` (B, 2, H, W), ``target`` (B, H, W)
    0/1 (class 1 = lane). Scalar, divided by the pixel count."""
    if target.dim() == 4:
        target = target.squeeze(1)
    t = target.long()
    w_pos, w_neg = class_weights(t)
    ce = F.cross_entropy(logits, t, reduction="none")
    w = torch.where(t == 1, w_pos, w_neg)
    return (w * ce).sum() / t.numel()


def segmentation_loss(output: str, logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Eq. 1 for a registry ``output`` kind (``"sigmoid"`` or ``"softmax"``)."""
    if output == "sigmoid":
        return weighted_bce_with_logits(logits, target)
    if output == "softmax":
        return weighted_softmax_ce(logits, target)
    raise ValueError(f"unknown output kind {output!r}")


def lane_probability(output: str, logits: torch.Tensor, logit_offset: float = 0.0) -> torch.Tensor:
    """Lane probability (B, H, W) from logits (B, C, H, W) of a registry ``output`` kind.

    ``logit_offset`` is subtracted from the lane logit (sigmoid) or from the lane-minus-background logit
    difference (softmax, where softmax[1] = sigmoid(x1 - x0)); see :func:`prior_logit_offset`."""
    if output == "sigmoid":
        x = logits[:, 0]
    else:
        x = logits[:, 1] - logits[:, 0]
    if logit_offset:
        x = x - logit_offset
    return torch.sigmoid(x)


def prior_logit_offset(positive_fraction: float) -> float:
    """The class-prior correction of eq. 1's weighting: log(N/P) for a positive pixel share P/(P+N).

    Weighting positives by N/(P+N) and negatives by P/(P+N) moves the loss-minimising logit of a pixel
    whose true lane probability is q from logit(q) to logit(q) + log(N/P) (a prior shift), so thin lines
    come out too wide at threshold 0.5. Subtracting log(N/P) from the logit recovers the calibrated
    probability q. The offset depends only on the training data's class balance, not on the weights."""
    pf = min(max(float(positive_fraction), 1e-6), 1 - 1e-6)
    return math.log((1.0 - pf) / pf)
