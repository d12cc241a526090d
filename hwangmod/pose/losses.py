"""Losses: focal (heatmap), smooth-L1 (box, centre offset, log depth), transformation loss (pose), stem axis.

The transformation loss is the mean distance of model points under the predicted and the GT pose (mm)
— ADD for asymmetric models, and for symmetric ones (models_info symmetries) the nearest-point version,
ADD-S — so it equals the evaluator's ADD / ADD-S for the same poses and points.
"""

from __future__ import annotations

import torch
from torch.nn import functional as F


def focal_heatmap_loss(logits: torch.Tensor, target: torch.Tensor, alpha: float = 2.0, beta: float = 4.0) -> torch.Tensor:
    """CenterNet's penalty-reduced focal loss: target 1 at object centres, a Gaussian around them."""
    p = torch.sigmoid(logits).clamp(1e-4, 1 - 1e-4)
    pos = target.eq(1).float()
    pos_loss = -torch.log(p) * (1 - p) ** alpha * pos
    neg_loss = -torch.log(1 - p) * p ** alpha * (1 - target) ** beta * (1 - pos)
    n = pos.sum().clamp(min=1.0)
    return (pos_loss.sum() + neg_loss.sum()) / n


def transformation_loss(R_pred, t_pred, R_gt, t_gt, pts, symmetric) -> torch.Tensor:
    """Per-instance mean point distance (mm). R (N,3,3), t (N,3), pts (N,P,3) model points (mm),
    symmetric (N,) bool: nearest-point distance (ADD-S) where True, corresponding points (ADD) otherwise."""
    pp = pts @ R_pred.transpose(1, 2) + t_pred[:, None, :]
    pg = pts @ R_gt.transpose(1, 2) + t_gt[:, None, :]
    add = (pp - pg).norm(dim=-1).mean(dim=1)
    if not bool(symmetric.any()):
        return add
    adds = torch.cdist(pg, pp).min(dim=2).values.mean(dim=1)  # each GT point to the nearest predicted one
    return torch.where(symmetric, adds, add)


def smooth_l1(pred, target, beta: float = 0.1) -> torch.Tensor:
    return F.smooth_l1_loss(pred, target, beta=beta, reduction="mean") if pred.numel() else pred.sum() * 0


def stem_axis_loss(R_pred, R_gt, sign_invariant: bool = False) -> torch.Tensor:
    """Per-instance 1 − cos of the angle between the stem axes R·ẑ (third columns; model +Z is the stem,
    :mod:`hwangmod.bop.stem`) of R_pred and R_gt (N, 3, 3): 0 when aligned, 1 at 90 deg, 2 when flipped.
    ``sign_invariant``: 1 − |cos| for a model whose two poles cannot be told apart (citrus can: the calyx)."""
    return axis_cos_loss(R_pred[..., :, 2], R_gt[..., :, 2], sign_invariant)


def axis_cos_loss(a, b, sign_invariant: bool = False) -> torch.Tensor:
    """Per-row 1 − cos of the angle between the vectors a and b (..., 3) (any length; 1 − |cos| when
    ``sign_invariant``): the stem loss of the rotation head and of the stem stage."""
    c = (a * b).sum(-1) / (a.norm(dim=-1) * b.norm(dim=-1)).clamp(min=1e-9)
    return 1.0 - (c.abs() if sign_invariant else c)
