"""Ground truth of one split as the evaluators need it: per image K, depth scale and GT instances,
targets (test_targets_bop19.json when present, else the toolkit's rule on gt_info), model points.

Files are read through :mod:`hwangmod.bop.dataset` (load_scene, load_models); units as in BOP (mm, px).
Ground-truth rotations are read with the ``nearest`` rule (:mod:`hwangmod.bop.rotations`): another tool's
rounded near-rotations are replaced by the nearest rotation, and ``SplitGT.notes`` says how many."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from hwangmod.bop import dataset as bop_dataset
from hwangmod.bop import jsonio, layout, targets
from hwangmod.bop.rotations import NEAR_TOL
from hwangmod.core.classes import ClassMap, as_class_map


@dataclass
class Model:
    pts: np.ndarray  # evaluation points (mm), models_eval vertices
    faces: np.ndarray
    diameter: float
    symmetric: bool
    info: dict
    tree: cKDTree = field(repr=False, default=None)


@dataclass
class SplitGT:
    root: Path
    split: str
    images: dict  # (scene, im) -> {"K", "depth_scale", "gts": [...], "infos": [...]}
    targets: list  # [{scene_id, im_id, obj_id, inst_count}]
    models: dict  # obj_id -> Model
    width: int
    height: int
    classes: ClassMap | None = None  # the dataset's class map (classes.json; None: the default)
    notes: list = field(default_factory=list)  # what loading changed or could not provide (printed by eval)
    has_depth: bool = True  # every scene has depth/ (VSD needs it)

    @property
    def class_map(self) -> ClassMap:
        """The class map, the default one (over the models) when none was loaded."""
        return self.classes if self.classes is not None else as_class_map(sorted(self.models))

    def depth(self, scene: int, im: int) -> np.ndarray:
        from hwangmod.bop.images import load_depth

        sl = layout.DatasetLayout(self.root).scene(self.split, scene)
        return load_depth(sl.depth(im), self.images[(scene, im)]["depth_scale"])


def load_models(root: Path) -> dict[int, Model]:
    """{obj_id: Model} of the dataset's evaluation models (models_eval/ when present, else models/)."""
    info, meshes = bop_dataset.load_models(bop_dataset.eval_models_dir(layout.DatasetLayout(root)))
    out = {}
    for o, m in meshes.items():
        rec = info[o]
        sym = bool(rec.get("symmetries_continuous") or rec.get("symmetries_discrete"))
        out[o] = Model(m.vertices, m.faces, float(rec["diameter"]), sym, rec, cKDTree(m.vertices))
    return out


def load_split(root, split: str) -> SplitGT:
    root = Path(root)
    dl = layout.DatasetLayout(root)
    dl.require_split(split)
    cam = jsonio.load_camera(dl.camera)
    images, scenes = {}, {}
    fixed, worst, has_depth = 0, 0.0, True
    for sid in dl.scene_ids(split):
        sc = bop_dataset.load_scene(dl.scene(split, sid), rotations="nearest")
        n, w = sc.rotation_fixes()
        fixed, worst = fixed + n, max(worst, w)
        has_depth &= sc.layout.image_dir(layout.DEPTH_DIR).is_dir()
        scenes[sid] = (sc.gt, sc.gt_info)
        for im, gts in sc.gt.items():
            c = sc.camera[im]
            images[(sid, im)] = {"K": c["cam_K"], "depth_scale": c["depth_scale"], "gts": gts,
                                 "infos": sc.gt_info[im]}
    tp = dl.targets("bop19")
    tg = jsonio.load_targets(tp) if split.startswith("test") and tp.exists() else targets.targets_bop19(scenes)
    notes = []
    if fixed:
        notes.append(f"{fixed} ground-truth cam_R_m2c were replaced by their nearest rotation (rounded values of "
                     f"another tool, off a rotation by up to {worst:.3g}; accepted up to {NEAR_TOL:g})")
    return SplitGT(root, split, images, tg, load_models(root), cam["width"], cam["height"],
                   bop_dataset.dataset_classes(root), notes, has_depth)


def group_results(results) -> dict:
    """{(scene, im, obj): [rows sorted by decreasing score]}"""
    out: dict = {}
    for r in results:
        out.setdefault((r["scene_id"], r["im_id"], r["obj_id"]), []).append(r)
    for v in out.values():
        v.sort(key=lambda r: -r["score"])
    return out
