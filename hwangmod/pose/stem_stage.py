"""The stem stage: a small CNN on a crop around each fruit that predicts its stem axis.

At 160×120 a fruit is 10–30 px wide and its calyx a few pixels; the detector's stride-8 cell sees the
fruit as one or two cells, and a rotation head read there learns the stem only where the pose prior
gives it (orchard fruit hang stem up). This stage looks at the fruit alone: a ``CROP`` × ``CROP`` crop of
the full-resolution image (``CONTEXT`` × the box's longer side, centred on the box), RGB.

Frames. The crop is taken about the ray through its centre pixel, so the target is the stem axis
(camera frame: R·ẑ, model +Z is the stem) in the *ray frame* of that pixel (:func:`ray_frame`: z along
the ray, x the camera's x made orthogonal to it): a fruit looks the same wherever it is in the image,
and the ray frame says how. Augmentation keeps the target exact: the crop turned by θ on screen (OpenCV's
angle, counter-clockwise; image y down) turns the axis by Rz(−θ) about the ray (as :mod:`augment`), a
mirrored crop (x → −x) mirrors its x component — a fruit is symmetric about its stem axis, so its mirror
image is a fruit with the mirrored axis. Scale and a shift of the crop centre (± ``JITTER`` of the side)
mimic the detector's box error. Loss: 1 − cos (:func:`hwangmod.pose.losses.axis_cos_loss`).

Inference (:meth:`StemNet.predict_axes`): crops at the detections' boxes -> axes in the camera frame; the
predictor turns each detection's R by the smallest rotation that takes its R·ẑ onto that axis
(:func:`align_rotation`), so the pose and the stem never disagree.
"""

from __future__ import annotations

import math
import sys
import time

import cv2
import numpy as np
import torch
from torch import nn

from hwangmod.pose.augment import augment_colour
from hwangmod.pose.losses import axis_cos_loss

CROP = 32  # crop side (px) the network sees
CONTEXT = 1.4  # crop side = CONTEXT × the longer side of the fruit's box (image px)
JITTER = 0.08  # training: crop centre shifted by N(0, JITTER × side) per axis, side scaled by U(0.9, 1.1)
STEM_FILE = "stem.pt"  # the stage's weights in a run folder (beside final.pt; the predictor uses it when present)
STEM_MIN_VISIB = 0.3  # fruit less visible than this are not trained on (the calyx is often hidden)


def ray_frame(K, uv) -> np.ndarray:
    """(N, 2) pixels -> (N, 3, 3) rotations whose columns are the ray frame's x, y, z in the camera frame:
    z the unit ray through the pixel (K⁻¹ [u, v, 1]), x the camera's x made orthogonal to z, y = z × x."""
    uv = np.asarray(uv, float).reshape(-1, 2)
    Kinv = np.linalg.inv(np.asarray(K, float))
    z = np.c_[uv, np.ones(len(uv))] @ Kinv.T
    z /= np.linalg.norm(z, axis=1, keepdims=True)
    x = np.array([1.0, 0.0, 0.0]) - z[:, :1] * z
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    return np.stack([x, np.cross(z, x), z], axis=2)


def crop_affine(centre, side: float, angle_deg: float = 0.0, flip: bool = False) -> np.ndarray:
    """The 2×3 affine map image px -> crop px: the square of ``side`` px about ``centre`` onto CROP×CROP,
    mirrored in x first when ``flip``, then turned by ``angle_deg`` (OpenCV's sense, as
    ``cv2.getRotationMatrix2D``)."""
    a = math.radians(angle_deg)
    s = CROP / side
    A = s * np.array([[math.cos(a), math.sin(a)], [-math.sin(a), math.cos(a)]]) @ np.diag([-1.0 if flip else 1.0, 1.0])
    c = (CROP - 1) / 2.0
    return np.c_[A, np.array([c, c]) - A @ np.asarray(centre, float)]


def axis_in_crop(axis_ray, angle_deg: float = 0.0, flip: bool = False) -> np.ndarray:
    """The stem axis (3,) in the ray frame of an un-turned crop -> in the frame of the crop that
    :func:`crop_affine` makes with ``angle_deg`` and ``flip`` (mirror x, then Rz(−θ))."""
    a = np.asarray(axis_ray, float) * np.array([-1.0 if flip else 1.0, 1.0, 1.0])
    t = -math.radians(angle_deg)
    Rz = np.array([[math.cos(t), -math.sin(t), 0.0], [math.sin(t), math.cos(t), 0.0], [0.0, 0.0, 1.0]])
    return Rz @ a


def align_rotation(R: np.ndarray, axis) -> np.ndarray:
    """``R`` (3, 3) turned by the smallest rotation that takes its third column (the stem) onto ``axis``."""
    u = R[:, 2] / np.linalg.norm(R[:, 2])
    v = np.asarray(axis, float) / np.linalg.norm(axis)
    k, c = np.cross(u, v), float(u @ v)
    if c < -1 + 1e-9:  # opposite: half a turn about any axis normal to u
        n = np.cross(u, [1.0, 0.0, 0.0] if abs(u[0]) < 0.9 else [0.0, 1.0, 0.0])
        n /= np.linalg.norm(n)
        return (2 * np.outer(n, n) - np.eye(3)) @ R
    Kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return (np.eye(3) + Kx + Kx @ Kx / (1 + c)) @ R


def crop_window(box) -> tuple[np.ndarray, float]:
    """[x1, y1, x2, y2] px -> (centre (2,), crop side px)."""
    b = np.asarray(box, float)
    return np.array([(b[0] + b[2]) / 2, (b[1] + b[3]) / 2]), CONTEXT * max(b[2] - b[0], b[3] - b[1], 2.0)


def _crop(image, M) -> np.ndarray:
    return cv2.warpAffine(image, M, (CROP, CROP), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


class StemNet(nn.Module):
    """CROP×CROP RGB crop in [0, 1] -> the unit stem axis in the crop's ray frame (B, 3)."""

    def __init__(self, width: int = 32):
        super().__init__()

        def block(cin, cout, stride):
            return [nn.Conv2d(cin, cout, 3, stride, 1, bias=False), nn.BatchNorm2d(cout), nn.SiLU()]

        w = width
        self.features = nn.Sequential(*block(3, w, 1), *block(w, w, 2), *block(w, w, 1), *block(w, 2 * w, 2),
                                      *block(2 * w, 2 * w, 2))  # 32 -> 4
        self.head = nn.Sequential(nn.Flatten(), nn.Linear(2 * w * (CROP // 8) ** 2, 128), nn.SiLU(), nn.Linear(128, 3))

    def forward(self, x):
        mean = x.new_tensor([0.485, 0.456, 0.406]).view(1, 3, 1, 1)
        std = x.new_tensor([0.229, 0.224, 0.225]).view(1, 3, 1, 1)
        a = self.head(self.features((x - mean) / std))
        return a / a.norm(dim=1, keepdim=True).clamp(min=1e-6)

    @torch.no_grad()
    def predict_axes(self, rgb: np.ndarray, K, boxes) -> np.ndarray:
        """``rgb`` (H, W, 3) uint8, ``K`` its intrinsics, ``boxes`` (N, 4) [x1, y1, x2, y2] px -> (N, 3) unit
        stem axes in the camera frame."""
        if len(boxes) == 0:
            return np.zeros((0, 3))
        wins = [crop_window(b) for b in boxes]
        x = np.stack([_crop(rgb, crop_affine(c, s)) for c, s in wins]).astype(np.float32) / 255.0
        self.eval()
        a = self(torch.from_numpy(x).permute(0, 3, 1, 2)).double().numpy()
        F = ray_frame(K, np.array([c for c, _ in wins]))
        return np.einsum("nij,nj->ni", F, a)


def stem_samples(ds, min_visib: float = STEM_MIN_VISIB) -> list[tuple]:
    """Every fruit with visib_fract >= ``min_visib`` of a full-resolution BopDataset -> [(item index, box,
    stem axis in the camera frame)]; box: the amodal box [x1, y1, x2, y2] (px edges, bbox_obj)."""
    out = []
    for i in range(len(ds)):
        it = ds[i]
        for b, a, vf in zip(it["boxes"], it["stem_axis"], it["visib_fract"]):
            if vf >= min_visib and b[2] > b[0]:
                out.append((i, np.asarray(b, float), np.asarray(a, float)))
    return out


def _batch(ds, samples, idx, rng, augment: bool = True):
    xs, ys = [], []
    for k in idx:
        i, box, axis = samples[k]
        it = ds[i]
        centre, side = crop_window(box)
        ray = ray_frame(it["K"], centre)[0]
        angle, flip = 0.0, False
        if augment:
            side *= rng.uniform(0.9, 1.1)
            centre = centre + rng.normal(0, JITTER * side, 2)
            angle, flip = rng.uniform(-180, 180), bool(rng.random() < 0.5)
        crop = _crop(it["image"], crop_affine(centre, side, angle, flip))
        xs.append(augment_colour(crop, rng) if augment else crop)
        ys.append(axis_in_crop(ray.T @ axis, angle, flip))
    x = torch.from_numpy(np.stack(xs).astype(np.float32) / 255.0).permute(0, 3, 1, 2)
    return x, torch.from_numpy(np.stack(ys).astype(np.float32))


def train_stem(ds, steps: int, seed: int = 0, batch: int = 64, lr: float = 3e-3, budget_s: float | None = None,
               progress: bool = False, min_visib: float = STEM_MIN_VISIB) -> tuple[StemNet, dict]:
    """Train a :class:`StemNet` on every fruit of ``ds`` (a full-resolution BopDataset, cached) for ``steps``
    steps of ``batch`` crops (AdamW, cosine schedule; stops early past ``budget_s`` seconds) -> (net, info
    {steps, samples, loss (mean of the last 20 steps)})."""
    torch.manual_seed(seed)
    net = StemNet()
    samples = stem_samples(ds, min_visib)
    info = {"steps": 0, "samples": len(samples), "loss": None}
    if not samples or steps <= 0:
        return net, info
    opt = torch.optim.AdamW(net.parameters(), lr=lr, weight_decay=1e-4)
    rng = np.random.default_rng([seed, 5751])
    t0, losses = time.perf_counter(), []
    net.train()
    for step in range(steps):
        for g in opt.param_groups:
            g["lr"] = lr * 0.5 * (1 + math.cos(math.pi * step / steps))
        x, y = _batch(ds, samples, rng.integers(0, len(samples), batch), rng)
        loss = axis_cos_loss(net(x), y).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
        info["steps"] = step + 1
        if progress and (step + 1) % 50 == 0:
            print(f"\rstem stage step {step + 1}/{steps} loss {np.mean(losses[-20:]):.3f}", end="", file=sys.stderr)
        if budget_s is not None and time.perf_counter() - t0 > budget_s:
            break
    if progress:
        print(file=sys.stderr)
    info["loss"] = float(np.mean(losses[-20:]))
    net.eval()
    return net, info
