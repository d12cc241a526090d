"""``BopDataset``: BOP images and annotations for training code (numpy out; torch only if you ask).

Each item is a dict::

    image       (H, W, 3) uint8 RGB (resized to ``size`` = (W, H) when given)
    K           (3, 3) float64 intrinsics of the returned image (OpenCV pixel centres, rescaled with it)
    obj_ids     (N,) int  — 1 = ripe, 2 = unripe
    boxes       (N, 4) float [x1, y1, x2, y2] px: the amodal box (bbox_obj, in-image part for truncated fruit)
    boxes_visib (N, 4) float: the visible box (bbox_visib)
    R, t        (N, 3, 3), (N, 3) model -> camera, t in mm
    visib_fract (N,) float
    stem_axis   (N, 3) float: the stem (peduncle) direction in the camera frame, R·ẑ (unit; model +Z)
    stem_point  (N, 3) float mm, camera frame: R·p_stem + t, p_stem the top of the model along +Z
    stem_px     (N, 2) float px: the stem point in the returned image (NaN behind the camera); both NaN
                for an obj_id the dataset's models_info does not describe (:mod:`hwangmod.bop.stem`)
    masks, masks_visib  (N, H, W) bool, only with ``masks=True``
    depth       (H, W) float32 mm, 0 = invalid, only with ``depth`` set: ``"noisy"`` (depth_noisy/, the
                D435 model), ``"exact"`` (depth/) or ``"auto"`` (depth_noisy/ where the scene has it, else
                depth/); resized nearest-neighbour (depth is never blended across an edge)
    scene_id, im_id, gt_ids

``R`` is a proper rotation: a dataset another tool wrote with rounded near-rotations (LM-O) gets the
nearest rotation (:mod:`hwangmod.bop.rotations`). Datasets without depth/ or masks load as long as
``depth`` / ``masks`` do not ask for them.

Filters: ``min_visib_fract`` (instances below are dropped), ``classes`` (obj_ids), ``scenes``; images left
without instances are kept unless ``skip_empty``. Loading decodes only what is asked for; ``cache=True``
keeps the decoded (resized) images in memory, so epochs after the first cost no decoding.
The stem keys are derived from the pose and models_info (no file of their own; docs/format.md "Stem").
``ShardDataset`` items carry ``stem_axis`` only (the shards hold no models).
``MixedDataset`` draws from several datasets by ratio (e.g. virtual 7 : real 3), deterministically.
In a ``torch.utils.data.DataLoader`` pass ``collate_fn=hwangmod.data.collate`` (fruit counts vary)::

    loader = DataLoader(BopDataset(root, "train_pbr", size=(640, 480)), batch_size=8, shuffle=True,
                        collate_fn=collate)
    for batch in loader:  # batch["image"]: (8, 3, 480, 640); batch["boxes"]: a list of 8 (N_i, 4) tensors
        ...
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from hwangmod.bop import images, layout, stem
from hwangmod.bop.dataset import load_scene
from hwangmod.core.errors import HwangmodError
from hwangmod.core.geometry import scale_intrinsics

DEPTH_SOURCES = (None, "auto", "noisy", "exact")


def depth_path(sl, im_id: int, source: str = "auto") -> Path:
    """The depth PNG an item reads: depth_noisy/ for ``noisy`` (and for ``auto`` where it exists), else depth/."""
    noisy = sl.depth(im_id, noisy=True)
    if source == "noisy" or (source == "auto" and noisy.exists()):
        if not noisy.exists():
            raise HwangmodError("no depth_noisy image (render with [depth_noise] enabled = true)", noisy)
        return noisy
    return sl.depth(im_id)


class BopDataset:
    def __init__(self, root, split: str, size: tuple[int, int] | None = None, min_visib_fract: float = 0.0,
                 classes=None, scenes=None, masks: bool = False, cache: bool = False, skip_empty: bool = False,
                 depth: str | None = None):
        root = Path(root)
        if depth not in DEPTH_SOURCES:
            raise HwangmodError(f"depth must be one of {DEPTH_SOURCES[1:]} or None, got {depth!r}")
        self.depth = depth
        self._depth_cache: dict[int, np.ndarray] = {}
        dl = layout.DatasetLayout(root)
        dl.require_split(split)
        self.root, self.split, self.size, self.masks, self.cache = root, split, size, masks, cache
        self._cache: dict[int, np.ndarray] = {}
        self.stem_points = stem.dataset_stem_points(root)
        self.items = []
        classes = class_filter(classes)
        for sid in dl.scene_ids(split):
            if scenes is not None and sid not in scenes:
                continue
            sl = dl.scene(split, sid)
            if masks and not (sl.image_dir(layout.MASK_DIR).is_dir() and sl.image_dir(layout.MASK_VISIB_DIR).is_dir()):
                raise HwangmodError(f"no {layout.MASK_DIR}/ or {layout.MASK_VISIB_DIR}/ folder: masks=True needs "
                                    "the dataset's masks", sl.dir)
            sc = load_scene(sl, rotations="nearest")  # other tools' rounded near-rotations: the nearest rotation
            cams, sgt, info = sc.camera, sc.gt, sc.gt_info
            for im in sc.im_ids:
                keep = keep_instances(sgt[im], info[im], min_visib_fract, classes)
                if skip_empty and is_empty(info[im], keep):
                    continue
                self.items.append((sl, im, cams[im], [sgt[im][g] for g in keep], [info[im][g] for g in keep], keep))
        if not self.items:
            raise HwangmodError(f"split {split!r} has no images (after filters)", root)

    def __len__(self) -> int:
        return len(self.items)

    def _image(self, idx: int) -> np.ndarray:
        if idx in self._cache:
            return self._cache[idx]
        sl, im = self.items[idx][:2]
        rgb = resize_rgb(images.load_rgb(sl.find_rgb(im)), self.size)
        if self.cache:
            self._cache[idx] = rgb
        return rgb

    def _depth(self, idx: int) -> np.ndarray:
        if idx in self._depth_cache:
            return self._depth_cache[idx]
        sl, im, cam = self.items[idx][:3]
        d = images.load_depth(depth_path(sl, im, self.depth), cam["depth_scale"])
        if self.size is not None and (d.shape[1], d.shape[0]) != tuple(self.size):
            d = cv2.resize(d, tuple(self.size), interpolation=cv2.INTER_NEAREST)
        if self.cache:
            self._depth_cache[idx] = d
        return d

    def __getitem__(self, idx: int) -> dict:
        sl, im, cam, gts, infos, gt_ids = self.items[idx]
        rgb = self._image(idx)
        orig = None
        if self.size is not None:
            orig = images.header_size(sl.find_rgb(im))
        masks = None
        if self.masks:
            masks = [(images.load_mask(sl.mask(im, g)), images.load_mask(sl.mask_visib(im, g))) for g in gt_ids]
        out = build_item(rgb, orig, self.size, cam, gts, infos, gt_ids, sl.scene_id, im, masks,
                         stem_points=self.stem_points)
        if self.depth is not None:
            out["depth"] = self._depth(idx)
        return out

    def to_torch(self, item: dict) -> dict:
        """Image as a float CHW tensor in [0, 1], the rest as tensors (needs hwangmod[train])."""
        return to_torch(item)


def class_filter(classes) -> set[int] | None:
    """The ``classes`` filter (obj_ids) as a set, None for all."""
    return None if classes is None else set(int(c) for c in classes)


def keep_instances(gts: list[dict], infos: list[dict], min_visib_fract: float, classes: set[int] | None) -> list[int]:
    """The gt_ids a dataset item keeps: ``visib_fract >= min_visib_fract`` and obj_id in ``classes``."""
    return [g for g, (e, i) in enumerate(zip(gts, infos))
            if i["visib_fract"] >= min_visib_fract and (classes is None or e["obj_id"] in classes)]


def is_empty(infos: list[dict], keep: list[int]) -> bool:
    """True when none of the kept instances has a visible pixel (``skip_empty`` drops such images)."""
    return not any(infos[g]["visib_fract"] > 0 for g in keep)


def resize_rgb(rgb: np.ndarray, size) -> np.ndarray:
    """``rgb`` resized to ``size`` = (W, H) with INTER_AREA (as it is when already that size or None)."""
    if size is not None and (rgb.shape[1], rgb.shape[0]) != tuple(size):
        rgb = cv2.resize(rgb, tuple(size), interpolation=cv2.INTER_AREA)
    return rgb


def build_item(rgb, orig_size, size, cam: dict, gts: list[dict], infos: list[dict], gt_ids, scene_id: int, im_id: int,
               masks=None, stem_points: dict | None = None) -> dict:
    """One dataset item (the dict the module docstring describes) from the image ``rgb`` (already resized
    to ``size``), ``orig_size`` = (W0, H0) of the file (needed when ``size`` is given), the camera entry and
    the kept instances' scene_gt / gt_info entries; ``masks``: [(amodal, visible) bool arrays] at full size;
    ``stem_points``: {obj_id: model-frame stem point, mm} adds ``stem_point`` and ``stem_px`` (None: not)."""
    K = cam["cam_K"]
    sx = sy = 1.0
    if size is not None:
        W0, H0 = orig_size
        sx, sy = size[0] / W0, size[1] / H0
        K = scale_intrinsics(K, sx, sy)

    def box(b):
        if b[0] == -1 and b[2] == -1:
            return [0.0, 0.0, 0.0, 0.0]
        x0, y0, x1, y1 = b[0], b[1], b[0] + b[2] + 1, b[1] + b[3] + 1  # pixel edges
        return [x0 * sx, y0 * sy, x1 * sx, y1 * sy]

    out = {
        "image": rgb, "K": K, "scene_id": scene_id, "im_id": im_id, "gt_ids": np.array(gt_ids, int),
        "obj_ids": np.array([g["obj_id"] for g in gts], int),
        "boxes": np.array([box(i["bbox_obj"]) for i in infos], float).reshape(-1, 4),
        "boxes_visib": np.array([box(i["bbox_visib"]) for i in infos], float).reshape(-1, 4),
        "R": np.array([g["cam_R_m2c"] for g in gts], float).reshape(-1, 3, 3),
        "t": np.array([g["cam_t_m2c"] for g in gts], float).reshape(-1, 3),
        "visib_fract": np.array([i["visib_fract"] for i in infos], float),
    }
    out["stem_axis"] = stem.stem_axis(out["R"]).reshape(-1, 3)
    if stem_points is not None:
        p = np.array([stem_points.get(int(o), np.full(3, np.nan)) for o in out["obj_ids"]], float).reshape(-1, 3)
        out["stem_point"] = stem.stem_point(out["R"], out["t"], p).reshape(-1, 3)
        out["stem_px"] = stem.stem_pixel(K, out["stem_point"])
    if masks is not None:
        ms, vs = [], []
        for m, v in masks:
            if size is not None:
                m = cv2.resize(m.view(np.uint8), tuple(size), interpolation=cv2.INTER_NEAREST) > 0
                v = cv2.resize(v.view(np.uint8), tuple(size), interpolation=cv2.INTER_NEAREST) > 0
            ms.append(m)
            vs.append(v)
        shape = rgb.shape[:2]
        out["masks"] = np.array(ms, bool).reshape(-1, *shape)
        out["masks_visib"] = np.array(vs, bool).reshape(-1, *shape)
    return out


def to_torch(item: dict) -> dict:
    """Image as a float CHW tensor in [0, 1], the rest as tensors (needs hwangmod[train])."""
    from hwangmod.core.errors import require

    torch = require("torch", "train")
    out = {}
    for k, v in item.items():
        if k == "image":
            out[k] = torch.from_numpy(np.ascontiguousarray(v.transpose(2, 0, 1))).float() / 255.0
        elif isinstance(v, np.ndarray):
            out[k] = torch.from_numpy(v)
        else:
            out[k] = v
    return out


BATCHED = ("image", "K", "depth", "scene_id", "im_id")


def collate(items: list[dict]) -> dict:
    """``collate_fn`` for a ``torch.utils.data.DataLoader`` over BopDataset, MixedDataset or ShardDataset
    items (numpy or :func:`to_torch` items; needs hwangmod[train]). Fruit counts differ from image to image,
    so the default collate cannot stack the per-instance fields. Returns a dict: ``image`` (B, 3, H, W)
    float in [0, 1], ``K`` (B, 3, 3), ``depth`` (B, H, W) when present, ``scene_id`` and ``im_id`` (B,)
    stacked (images must share a size: pass ``size=``); every per-instance field (``obj_ids``, ``boxes``,
    ``boxes_visib``, ``R``, ``t``, ``visib_fract``, ``gt_ids``, masks) as a list of B tensors, one per image,
    with N_i rows each (N_i = 0 for an image without fruit)."""
    from hwangmod.core.errors import require

    torch = require("torch", "train")
    if not items:
        raise HwangmodError("collate needs at least one item")
    items = [it if torch.is_tensor(it["image"]) else to_torch(it) for it in items]
    shapes = {tuple(it["image"].shape) for it in items}
    if len(shapes) > 1:
        raise HwangmodError(f"images of one batch differ in size {sorted(shapes)}: give the dataset size=(W, H)")
    out = {}
    for k in items[0]:
        vals = [it[k] for it in items]
        if k in ("scene_id", "im_id"):
            out[k] = torch.tensor([int(v) for v in vals])
        elif k in BATCHED:
            out[k] = torch.stack(vals)
        else:
            out[k] = vals
    return out


class MixedDataset:
    """Items drawn from several datasets by weight: item i comes from source j with probability w_j
    (a fixed, seeded assignment), cycling through each source in a seeded random order."""

    def __init__(self, sources, length: int | None = None, seed: int = 0):
        self.sources = [s for s, _ in sources]
        w = np.array([float(x) for _, x in sources])
        if len(w) == 0 or np.any(w < 0) or w.sum() <= 0:
            raise HwangmodError("MixedDataset needs at least one source with a positive weight")
        w = w / w.sum()
        n = length if length is not None else sum(len(s) for s in self.sources)
        counts = np.floor(w * n).astype(int)
        counts[np.argmax(w)] += n - counts.sum()
        rng = np.random.default_rng(seed)
        src = np.repeat(np.arange(len(w)), counts)
        rng.shuffle(src)
        perms = [rng.permutation(len(s)) for s in self.sources]
        pos = np.zeros(len(w), int)
        self.index = []
        for j in src:
            self.index.append((int(j), int(perms[j][pos[j] % len(perms[j])])))
            pos[j] += 1

    def __len__(self) -> int:
        return len(self.index)

    def __getitem__(self, i: int) -> dict:
        j, k = self.index[i]
        return self.sources[j][k]
