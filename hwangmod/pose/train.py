"""Training: targets per feature cell, the loss, the loop, checkpoints (``hwangmod train``).

Targets (network input coordinates, stride 8): each fruit with visib_fract >= ``min_visib`` whose projected
centre (u, v) = π(t) lies in the image owns the cell containing it. The class heatmap is a Gaussian
around that cell (peak 1); at the cell: box = log of the distances from the cell centre to the edges of
the projected model box (in cells), offset = (u, v)/8 − cell centre, log depth = log(t_z / 1000 mm),
and the GT pose for the transformation loss. The box is :func:`hwangmod.core.boxes.projected_box` ([x1, y1,
x2, y2] over the projected points' pixel centres, points behind the camera dropped), the same box the
evaluators and the tracker use.
Loss = focal(heatmap) + box + 5·(offset + log depth) + transformation loss / diameter + stem loss, the stem
loss being 1 − cos between the predicted and the GT stem axis R·ẑ (:func:`hwangmod.pose.losses.stem_axis_loss`):
ADD-S on a near-sphere barely sees a tilt of the stem, this term sees nothing else.
With ``crop`` (w, h) each training sample is a random window of that size of the network-size image, at
its scale (K's principal point moved; :func:`crop_window`): a large input (``long_side``) at the cost per
step of a small one; prediction runs on the whole input (the network is fully convolutional).
With ``stem_ratio`` > 0 the stem stage (:mod:`hwangmod.pose.stem_stage`) trains after the detector, that
many steps per detector step, into OUT/stem.pt (off by default).
Deterministic for a seed (torch and numpy seeded; single-process loading; the order of images per epoch
from the seed and epoch).
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hwangmod.bop.dataset import dataset_classes
from hwangmod.core.atomic import atomic_path, write_text_atomic
from hwangmod.core.boxes import projected_box
from hwangmod.core.classes import class_index, class_obj_ids
from hwangmod.core.errors import HwangmodError, require
from hwangmod.core.geometry import project_cam

torch = require("torch", "train")

from hwangmod.pose.augment import augment_6d, augment_colour  # noqa: E402
from hwangmod.pose.geometry import axis_angle_to_matrix, translation_from_centre  # noqa: E402
from hwangmod.pose.inputs import network_input  # noqa: E402
from hwangmod.pose.losses import focal_heatmap_loss, smooth_l1, stem_axis_loss, transformation_loss  # noqa: E402
from hwangmod.pose.model import INPUT_CHANNELS, STRIDE, EfficientPose, PoseConfig, input_size  # noqa: E402
from hwangmod.pose.stem_stage import STEM_FILE  # noqa: E402

LOSS_POINTS = 128
STEM_WEIGHT = 1.0  # weight of the stem-axis loss (1 - cos; 0.13 at a 30 deg tilt)
STEM_RATIO = 0.0  # stem-stage steps (pose/stem_stage.py) per detector step; 0 (default): none (opt-in, docs/trainer.md)
NEIGHBOUR_REACH = 1  # cells around an object's centre cell that regress it too (encode; 0: the centre cell alone)
STEM_SHARE = 0.1  # with a time budget: the share of it the stem stage gets (after the detector)


@dataclass
class ModelPoints:
    """Per obj_id: loss points (mm), diameter, symmetric flag (from the dataset's models)."""

    pts: dict
    diameter: dict
    symmetric: dict

    @classmethod
    def from_dataset(cls, root) -> ModelPoints:
        from hwangmod.evaluate.data import load_models

        ms = load_models(Path(root))
        pts = {o: m.pts[np.unique(np.linspace(0, len(m.pts) - 1, LOSS_POINTS).astype(int))] for o, m in ms.items()}
        return cls(pts, {o: m.diameter for o, m in ms.items()}, {o: m.symmetric for o, m in ms.items()})

    def to_json(self) -> dict:
        return {str(o): {"pts": self.pts[o].tolist(), "diameter": self.diameter[o], "symmetric": self.symmetric[o]}
                for o in self.pts}

    @classmethod
    def from_json(cls, d) -> ModelPoints:
        return cls({int(o): np.array(v["pts"]) for o, v in d.items()}, {int(o): v["diameter"] for o, v in d.items()},
                   {int(o): v["symmetric"] for o, v in d.items()})


def _cell_target(j: int, i: int, u: float, v: float, box, o: int, R, t, centre: bool) -> dict:
    """The regression targets of the object (projected centre (u, v), box, pose) at cell (j, i)."""
    cxp, cyp = (i + 0.5) * STRIDE, (j + 0.5) * STRIDE
    dist = np.maximum([cxp - box[0], cyp - box[1], box[2] - cxp, box[3] - cyp], 0.5) / STRIDE
    return {"cell": (j, i), "obj": int(o), "box": np.log(dist), "off": (u / STRIDE - i - 0.5, v / STRIDE - j - 0.5),
            "logz": math.log(t[2] / 1000.0), "R": R, "t": t, "centre": centre}


def encode(item: dict, W: int, H: int, mp: ModelPoints, num_classes: int, min_visib: float = 0.1,
           classes=None, reach: int = NEIGHBOUR_REACH) -> dict:
    """Targets of one (network-size) sample; see the module docstring. The heatmap channel of an instance
    is its class index in ``classes`` (the dataset's ClassMap: ripe 0, unripe 1; default obj_id - 1).
    ``reach``: the cells up to this many cells from an object's centre cell whose centres lie inside its
    box regress it too (``centre`` False; each such cell goes to the object whose centre is nearest, never
    to one when it is another's centre cell), so a heatmap peak one cell off still decodes the right
    centre, box and pose."""
    w, h = W // STRIDE, H // STRIDE
    hm = np.zeros((num_classes, h, w), np.float32)
    K = item["K"]
    inst, objs = [], []
    for o, R, t, vf in zip(item["obj_ids"], item["R"], item["t"], item["visib_fract"]):
        if vf < min_visib or o not in mp.pts or t[2] <= 1.0:
            continue
        u, v = project_cam(K, np.asarray(t, float).reshape(1, 3))[0][0]
        if not (0 <= u < W and 0 <= v < H):
            continue
        box = projected_box(K, R, t, mp.pts[o])
        if box is None:  # no model point in front of the camera
            continue
        i, j = int(u // STRIDE), int(v // STRIDE)
        sigma = max(0.5, min(box[2] - box[0], box[3] - box[1]) / STRIDE / 6.0)
        ys, xs = np.mgrid[0:h, 0:w]
        g = np.exp(-((xs - i) ** 2 + (ys - j) ** 2) / (2 * sigma**2)).astype(np.float32)
        c = class_index(o, classes)
        if not 0 <= c < num_classes:
            continue
        hm[c] = np.maximum(hm[c], g)
        hm[c, j, i] = 1.0
        inst.append(_cell_target(j, i, u, v, box, o, R, t, True))
        objs.append((j, i, u, v, box, o, R, t))
    centres = {e["cell"] for e in inst}
    near: dict = {}  # cell -> (squared distance of the object's centre from the cell centre, object index)
    for k, (j, i, u, v, box, *_rest) in enumerate(objs):
        for jj in range(max(0, j - reach), min(h, j + reach + 1)):
            for ii in range(max(0, i - reach), min(w, i + reach + 1)):
                cx, cy = (ii + 0.5) * STRIDE, (jj + 0.5) * STRIDE
                if (jj, ii) in centres or not (box[0] <= cx <= box[2] and box[1] <= cy <= box[3]):
                    continue
                d2 = (cx - u) ** 2 + (cy - v) ** 2
                if (jj, ii) not in near or d2 < near[(jj, ii)][0]:
                    near[(jj, ii)] = (d2, k)
    for (jj, ii), (_, k) in sorted(near.items()):
        j, i, u, v, box, o, R, t = objs[k]
        inst.append(_cell_target(jj, ii, u, v, box, o, R, t, False))
    return {"hm": hm, "inst": inst, "K": K}


PRESETS = {  # ``hwangmod train --preset``: the paper's set-up (EfficientPose phi 0 at 512 px, 80/20 split, 6D aug)
    "paper": {"phi": 0, "long_side": 512, "val_fraction": 0.2, "augment": True},
}


def check_crop(crop, size, default=None) -> tuple[int, int] | None:
    """``crop`` (w, h) or "WxH" (None: train on whole images; "auto": ``default``, the input size of the
    phi without ``long_side``, when it is smaller than ``size``) -> (w, h), multiples of 32 no larger than
    the network input ``size``; anything else is one line naming ``--crop``."""
    if crop == "auto":
        fits = default is not None and default[0] <= size[0] and default[1] <= size[1]
        crop = tuple(default) if fits and tuple(default) != tuple(size) else None
    if crop is None:
        return None
    try:
        cw, ch = (int(v) for v in (crop.lower().split("x") if isinstance(crop, str) else crop))
    except (ValueError, TypeError):
        raise HwangmodError(f"--crop must be WxH in network pixels (e.g. 160x128), got {crop!r}") from None
    if cw % 32 or ch % 32 or not (32 <= cw <= size[0] and 32 <= ch <= size[1]):
        raise HwangmodError(f"--crop must be multiples of 32 px within the {size[0]}x{size[1]} network input, "
                            f"got {cw}x{ch}")
    return cw, ch


def resolve_device(device: str = "auto") -> str:
    """``auto`` -> ``cuda`` when torch sees a GPU, else ``cpu``; ``cuda`` without one is an error."""
    if device not in ("auto", "cpu", "cuda"):
        raise HwangmodError(f"--device must be auto, cpu or cuda, got {device!r}")
    if device == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    if device == "cuda" and not torch.cuda.is_available():
        raise HwangmodError("--device cuda, but torch sees no CUDA GPU (this torch build: "
                            f"{torch.__version__}); use --device cpu or auto")
    return device


def held_out_scenes(scene_ids, fraction: float, seed: int) -> list[int]:
    """The ``fraction`` of scenes (at least one when fraction > 0) held out for validation, seeded; by
    scene, so the two views of a scene never fall on both sides."""
    ids = sorted(int(s) for s in scene_ids)
    if fraction <= 0 or len(ids) < 2:
        return []
    n = min(len(ids) - 1, max(1, int(round(fraction * len(ids)))))
    return sorted(int(s) for s in np.random.default_rng([seed, 80_20]).choice(ids, n, replace=False))


class _Samples(torch.utils.data.Dataset):
    """(epoch, index) -> (network input, heatmap, instances, K): augmented and encoded, with a random
    generator of its own per (seed, epoch, index), so any number of DataLoader workers gives the same batches."""

    def __init__(self, tr: Trainer):
        self.ds, self.size, self.mp, self.cfg = tr.ds, tr.size, tr.mp, tr.cfg
        self.seed, self.augment, self.min_visib, self.classes = tr.seed, tr.augment, tr.min_visib, tr.classes
        self.scale_range = (1.0, 1.0) if tr.cfg.input == "rgbd" else (0.85, 1.2)
        self.crop = tr.crop

    def __len__(self) -> int:
        return len(self.ds)

    def __getitem__(self, key):
        epoch, idx = key
        rng = np.random.default_rng([self.seed, epoch, idx])
        it = dict(self.ds[int(idx)])
        depth = it.get("depth")
        if self.augment:
            img = it["image"]
            if rng.random() < 0.5 and len(it["R"]):
                a = augment_6d(img, it["K"], it["R"], it["t"], rng.uniform(-30, 30), rng.uniform(*self.scale_range),
                               depth=depth)
                img, it["R"], it["t"] = a[:3]
                depth = a[4] if depth is not None else None
            it["image"] = augment_colour(img, rng)
        W, H = self.size
        if self.crop is not None:
            it, depth = crop_window(it, depth, self.crop, rng, self.min_visib)
            W, H = self.crop
        enc = encode(it, W, H, self.mp, self.cfg.num_classes, self.min_visib, self.classes, NEIGHBOUR_REACH)
        return network_input(it["image"], depth, self.cfg.input), enc["hm"], enc["inst"], enc["K"]


def crop_window(item: dict, depth, crop: tuple[int, int], rng, min_visib: float = 0.1) -> tuple[dict, object]:
    """A random ``crop`` (w, h) px window of a network-size sample, at the image's own scale: the image and
    depth sliced, K's principal point moved by the window's corner (the poses stay: the camera is the
    same, only its image is cut). The window holds the projected centre of one fruit drawn at random
    among those with visib >= ``min_visib`` in the image (uniform over such windows; any window when there
    is none), so a window of a one-fruit image is never empty. A fruit whose projected centre leaves the
    window is no target (:func:`encode`). -> (item, depth)."""
    H, W = item["image"].shape[:2]
    cw, ch = crop
    K0 = np.asarray(item["K"], float)
    cs = [project_cam(K0, np.asarray(t, float).reshape(1, 3))[0][0] for t, vf in zip(item["t"], item["visib_fract"])
          if vf >= min_visib and t[2] > 1.0]
    cs = [(u, v) for u, v in cs if 0 <= u < W and 0 <= v < H]
    xr, yr = (0, W - cw), (0, H - ch)
    if cs:
        u, v = cs[int(rng.integers(len(cs)))]
        xr = (max(0, int(u) - cw + 1), min(W - cw, int(u)))
        yr = (max(0, int(v) - ch + 1), min(H - ch, int(v)))
    x0, y0 = int(rng.integers(xr[0], xr[1] + 1)), int(rng.integers(yr[0], yr[1] + 1))
    K = np.array(item["K"], float, copy=True)
    K[0, 2] -= x0
    K[1, 2] -= y0
    item = {**item, "image": item["image"][y0:y0 + ch, x0:x0 + cw], "K": K}
    return item, (None if depth is None else depth[y0:y0 + ch, x0:x0 + cw])


def _collate(samples):
    x = torch.from_numpy(np.stack([s[0] for s in samples]))
    hm = torch.from_numpy(np.stack([s[1] for s in samples]))
    inst = [(b, e, s[3]) for b, s in enumerate(samples) for e in s[2]]
    return x, hm, inst


class Trainer:
    """EfficientPose training on a BOP split. ``input``: rgb or rgbd (depth_noisy where the data has it);
    ``device``: auto | cpu | cuda (CUDA adds mixed precision and ``workers`` DataLoader processes);
    ``val_fraction``: scenes held out (by scene, seeded; listed in OUT/split.json) for a validation loss."""

    def __init__(self, dataset_root, split="train", phi=0, out="runs/pose", seed=0, batch=16, lr=2e-3,
                 threads=1, min_visib=0.1, augment=True, progress=True, input="rgb", device="cpu", workers=None,
                 long_side=None, val_fraction=0.0, stem_ratio=STEM_RATIO, crop=None):
        from hwangmod.data import BopDataset

        torch.set_num_threads(max(1, int(threads)))
        self.out = Path(out)
        self.device = resolve_device(device)
        if input not in INPUT_CHANNELS:
            raise HwangmodError(f"--input must be one of {', '.join(INPUT_CHANNELS)}, got {input!r}")
        self.cfg = PoseConfig(phi=phi, input=input, long_side=long_side)
        depth = "auto" if input == "rgbd" else None
        probe = BopDataset(dataset_root, split, depth=depth)
        W0, H0 = (int(x) for x in probe[0]["image"].shape[1::-1])
        self.size = input_size(self.cfg, W0, H0)
        self.crop = check_crop(crop, self.size, input_size(PoseConfig(phi=phi, input=input), W0, H0))
        all_scenes = sorted({sl.scene_id for sl, *_ in probe.items})
        self.val_scenes = held_out_scenes(all_scenes, val_fraction, seed)
        train_scenes = [s for s in all_scenes if s not in self.val_scenes]
        self.ds = BopDataset(dataset_root, split, size=self.size, cache=True, depth=depth, scenes=set(train_scenes))
        self.val_ds = (BopDataset(dataset_root, split, size=self.size, cache=True, depth=depth, scenes=set(self.val_scenes))
                       if self.val_scenes else None)
        self.mp = ModelPoints.from_dataset(dataset_root)
        self.root, self.split, self.train_scenes = dataset_root, split, train_scenes
        self.stem_ratio, self.stem_info = stem_ratio, None
        self.classes = dataset_classes(dataset_root)
        self.seed, self.batch, self.lr, self.min_visib = seed, batch, lr, min_visib
        self.augment, self.progress = augment, progress
        self.workers = (min(4, max(1, (os.cpu_count() or 2) - 1)) if self.device == "cuda" else 0) if workers is None else workers
        self.amp = self.device == "cuda"
        self.amp_dtype = torch.bfloat16 if self.amp and torch.cuda.is_bf16_supported() else torch.float16
        self.scaler = torch.amp.GradScaler("cuda", enabled=self.amp and self.amp_dtype == torch.float16)
        torch.manual_seed(seed)
        self.model = EfficientPose(self.cfg).to(self.device)
        self.opt = torch.optim.AdamW(self.model.parameters(), lr=lr, weight_decay=1e-4)
        self.epoch, self.step, self.history = 0, 0, []
        self._elapsed = 0.0  # training seconds of earlier runs (resume with a budget)
        self.out.mkdir(parents=True, exist_ok=True)
        write_text_atomic(self.out / "split.json", json.dumps({"dataset": str(Path(dataset_root).resolve()), "split": split,
                                                              "train_scenes": train_scenes, "val_scenes": self.val_scenes}))

    # ------------------------------------------------------------------ data
    check_device = staticmethod(resolve_device)  # hwangmod.e2e asks it before rendering

    def _loader(self, ds, order, epoch: int, augment: bool = True):
        samples = _Samples(self)
        samples.ds, samples.augment = ds, self.augment and augment
        samples.crop = self.crop if augment else None  # validation: whole images
        keys = [(epoch, int(i)) for i in order]
        batches = [keys[k:k + self.batch] for k in range(0, len(keys), self.batch)]
        return torch.utils.data.DataLoader(samples, batch_sampler=batches, collate_fn=_collate,
                                           num_workers=self.workers, pin_memory=self.device == "cuda")

    def _batch(self, idxs, epoch: int = 0):
        """One batch (x, heatmaps, instances) of these dataset indices, in-process."""
        return next(iter(self._loader(self.ds, idxs, epoch)))

    # ------------------------------------------------------------------ loss
    def loss(self, out: dict, hm, inst):
        dev = hm.device
        f32 = dict(dtype=torch.float32, device=dev)
        out = {k: v.float() for k, v in out.items()}
        l_hm = focal_heatmap_loss(out["cls"], hm)
        if not inst:
            return l_hm, {"hm": l_hm.item(), "box": 0.0, "trans": 0.0, "pose": 0.0, "stem": 0.0}
        b = torch.tensor([i[0] for i in inst], device=dev)
        jj = torch.tensor([i[1]["cell"][0] for i in inst], device=dev)
        ii = torch.tensor([i[1]["cell"][1] for i in inst], device=dev)
        box_p = out["box"][b, :, jj, ii]
        tr_p = out["trans"][b, :, jj, ii]
        rot_p = out["rot"][b, :, jj, ii]
        box_t = torch.tensor(np.array([i[1]["box"] for i in inst]), **f32)
        off_t = torch.tensor([i[1]["off"] for i in inst], **f32)
        logz_t = torch.tensor([i[1]["logz"] for i in inst], **f32)
        l_box = smooth_l1(box_p, box_t)
        l_tr = smooth_l1(tr_p[:, :2], off_t) + smooth_l1(tr_p[:, 2], logz_t, beta=0.02)
        K = torch.tensor(np.array([i[2] for i in inst]), **f32)
        uv = torch.stack([(ii.float() + 0.5 + tr_p[:, 0]) * STRIDE, (jj.float() + 0.5 + tr_p[:, 1]) * STRIDE], 1)
        t_pred = translation_from_centre(uv, torch.exp(tr_p[:, 2]) * 1000.0, K)
        R_pred = axis_angle_to_matrix(rot_p)
        objs = [i[1]["obj"] for i in inst]
        pts = torch.tensor(np.stack([self.mp.pts[o] for o in objs]), **f32)
        sym = torch.tensor([self.mp.symmetric[o] for o in objs], device=dev)
        diam = torch.tensor([self.mp.diameter[o] for o in objs], **f32)
        R_gt = torch.tensor(np.array([i[1]["R"] for i in inst]), **f32)
        t_gt = torch.tensor(np.array([i[1]["t"] for i in inst]), **f32)
        l_pose = (transformation_loss(R_pred, t_pred, R_gt, t_gt, pts, sym) / diam).mean()
        l_stem = stem_axis_loss(R_pred, R_gt).mean()
        total = l_hm + l_box + 5.0 * l_tr + l_pose + STEM_WEIGHT * l_stem
        return total, {"hm": l_hm.item(), "box": l_box.item(), "trans": l_tr.item(), "pose": l_pose.item(),
                       "stem": l_stem.item()}

    def _forward(self, x):
        with torch.autocast("cuda", dtype=self.amp_dtype, enabled=self.amp):
            return self.model(x.to(self.device, non_blocking=True))

    @torch.no_grad()
    def validate(self) -> float | None:
        """Mean loss over the held-out scenes (no augmentation; None without any)."""
        if self.val_ds is None:
            return None
        self.model.eval()
        tot, n = 0.0, 0
        for x, hm, inst in self._loader(self.val_ds, range(len(self.val_ds)), 0, augment=False):
            loss, _ = self.loss(self._forward(x), hm.to(self.device), inst)
            tot, n = tot + loss.item(), n + 1
        return tot / max(n, 1)

    # ------------------------------------------------------------------ loop
    def fit(self, epochs: int, budget_s: float | None = None, log_every: int = 10, stop_after: int | None = None,
            max_steps: int | None = None) -> list[dict]:
        """Train up to ``epochs`` (the LR schedule spans them all, or ``max_steps`` when given); ``budget_s``
        stops early (after the running batch), ``stop_after`` after that many epochs in total, ``max_steps``
        after that many steps (each leaves a resumable last.pt)."""
        n = len(self.ds)
        steps_per_epoch = max(1, math.ceil(n / self.batch))
        total_steps = max_steps or epochs * steps_per_epoch
        budget_all = budget_s
        if budget_s is not None and self.stem_ratio > 0:
            budget_s = budget_s * (1 - STEM_SHARE)
        t0 = time.perf_counter()
        seen = 0
        while self.epoch < epochs:
            order = np.random.default_rng([self.seed, self.epoch]).permutation(n)
            self.model.train()
            agg = {}
            for x, hm, inst in self._loader(self.ds, order, self.epoch):
                # cosine schedule over the planned steps, or over the time budget when one is given
                frac = (time.perf_counter() - t0 + self._elapsed) / budget_s if budget_s else self.step / max(total_steps, 1)
                lr = self.lr * 0.5 * (1 + math.cos(math.pi * min(frac, 1.0)))
                for g in self.opt.param_groups:
                    g["lr"] = lr
                loss, parts = self.loss(self._forward(x), hm.to(self.device, non_blocking=True), inst)
                self.opt.zero_grad()
                self.scaler.scale(loss).backward()
                self.scaler.unscale_(self.opt)
                torch.nn.utils.clip_grad_norm_(self.model.parameters(), 10.0)
                self.scaler.step(self.opt)
                self.scaler.update()
                self.step += 1
                seen += len(x)
                for key, v in parts.items():
                    agg[key] = agg.get(key, 0.0) + v
                agg["loss"] = agg.get("loss", 0.0) + loss.item()
                agg["n"] = agg.get("n", 0) + 1
                el = time.perf_counter() - t0
                if self.progress and self.step % log_every == 0:
                    rate = seen / el
                    left = (budget_s - el) if budget_s else ((total_steps - self.step) * self.batch / rate if rate else 0)
                    left = max(0.0, left)  # the running batch may end past the budget: never "ETA -0.0"
                    print(f"\repoch {self.epoch + 1}/{epochs} step {self.step}/{total_steps} loss {loss.item():.3f} "
                          f"{rate:.1f} img/s ETA {left / 60:.1f} min", end="", file=sys.stderr)
                if (budget_s is not None and el > budget_s) or (max_steps is not None and self.step >= max_steps):
                    break
            self.epoch += 1
            rec = {"epoch": self.epoch, "step": self.step, "seconds": time.perf_counter() - t0,
                   **{k: v / agg["n"] for k, v in agg.items() if k != "n"}}
            val = self.validate()
            if val is not None:
                rec["val_loss"] = val
            self.history.append(rec)
            self.save(self.out / "last.pt")
            if budget_s is not None and time.perf_counter() - t0 > budget_s:
                break
            if max_steps is not None and self.step >= max_steps:
                break
            if stop_after is not None and self.epoch >= stop_after:
                return self.history
        if self.progress:
            print(file=sys.stderr)
        self.save(self.out / "final.pt")
        (self.out / STEM_FILE).unlink(missing_ok=True)  # never a stale stem stage beside new weights
        if self.stem_ratio > 0:
            left = None if budget_all is None else max(1.0, budget_all - (time.perf_counter() - t0))
            self.fit_stem(int(round(self.stem_ratio * self.step)), budget_s=left)
        write_text_atomic(self.out / "history.json", json.dumps(self.history, indent=1))
        return self.history

    def fit_stem(self, steps: int, budget_s: float | None = None) -> dict:
        """Train the stem stage (:mod:`hwangmod.pose.stem_stage`) on the training scenes at full resolution
        for ``steps`` steps (or ``budget_s`` seconds) -> its info; weights in OUT/stem.pt, which the
        predictor uses when present."""
        from hwangmod.data import BopDataset
        from hwangmod.pose.stem_stage import CONTEXT, CROP, train_stem

        ds = BopDataset(self.root, self.split, cache=True, scenes=set(self.train_scenes))
        net, self.stem_info = train_stem(ds, steps, seed=self.seed, budget_s=budget_s, progress=self.progress)
        with atomic_path(self.out / STEM_FILE) as tmp:
            torch.save({"model": net.state_dict(), "info": self.stem_info, "crop": CROP, "context": CONTEXT}, tmp)
        return self.stem_info

    def save(self, path) -> None:
        """Checkpoint to ``path``, atomically (a crash mid-write leaves the previous checkpoint)."""
        with atomic_path(path) as tmp:
            torch.save({"config": self.cfg.to_dict(), "size": list(self.size), "model": self.model.state_dict(),
                        "class_obj_ids": class_obj_ids(self.classes),
                        "optimizer": self.opt.state_dict(), "epoch": self.epoch, "step": self.step, "seed": self.seed,
                        "history": self.history, "models": self.mp.to_json(), "lr": self.lr, "batch": self.batch}, tmp)

    def load(self, path) -> None:
        ck = load_checkpoint(path)
        if ck["config"] != self.cfg.to_dict() or tuple(ck["size"]) != tuple(self.size):
            raise HwangmodError("checkpoint was trained with another --phi or image size", path)
        self.model.load_state_dict(ck["model"])
        self.opt.load_state_dict(ck["optimizer"])
        self.epoch, self.step, self.history = ck["epoch"], ck["step"], ck["history"]


def load_checkpoint(path) -> dict:
    path = Path(path)
    if not path.exists():
        raise HwangmodError("checkpoint not found", path)
    try:
        return torch.load(path, map_location="cpu", weights_only=False)
    except Exception as exc:  # a truncated or foreign file
        raise HwangmodError(f"not a hwangmod checkpoint ({type(exc).__name__})", path) from None
