"""Ground truth of one split as the evaluators need it: per image K, depth scale and GT instances,
targets (test_targets_bop19.json when present, else the toolkit's rule on gt_info), model points.

Files are read through :mod:`hwangmod.bop.dataset` (load_scene, load_models); units as in BOP (mm, px).
Per image also the stem ground truth (:mod:`hwangmod.bop.stem`, derived from the pose and the model):
``stem_axis`` (N, 3) unit vectors and ``stem_point`` (N, 3) mm in the camera frame, ``stem_px`` (N, 2) px.
Ground-truth rotations are read with the ``nearest`` rule (:mod:`hwangmod.bop.rotations`): another tool's
rounded near-rotations are replaced by the nearest rotation, and ``SplitGT.notes`` says how many."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from hwangmod.bop import dataset as bop_dataset
from hwangmod.bop import jsonio, layout, stem, targets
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
    stem: np.ndarray | None = None  # model-frame stem point (mm, :mod:`hwangmod.bop.stem`); None: unknown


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
    stems = stem.dataset_stem_points(root)  # from models/, as BopDataset: the same stem point
    out = {}
    for o, m in meshes.items():
        rec = info[o]
        sym = bool(rec.get("symmetries_continuous") or rec.get("symmetries_discrete"))
        out[o] = Model(m.vertices, m.faces, float(rec["diameter"]), sym, rec, cKDTree(m.vertices), stems.get(o))
    return out


def load_split(root, split: str) -> SplitGT:
    root = Path(root)
    dl = layout.DatasetLayout(root)
    dl.require_split(split)
    cam = jsonio.load_camera(dl.camera)
    models = load_models(root)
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
                                 "infos": sc.gt_info[im], **stem_ground_truth(gts, c["cam_K"], models)}
    tp = dl.targets("bop19")
    tg = jsonio.load_targets(tp) if split.startswith("test") and tp.exists() else targets.targets_bop19(scenes)
    notes = []
    if fixed:
        notes.append(f"{fixed} ground-truth cam_R_m2c were replaced by their nearest rotation (rounded values of "
                     f"another tool, off a rotation by up to {worst:.3g}; accepted up to {NEAR_TOL:g})")
    return SplitGT(root, split, images, tg, models, cam["width"], cam["height"],
                   bop_dataset.dataset_classes(root), notes, has_depth)


def stem_ground_truth(gts: list[dict], K, models: dict) -> dict:
    """{stem_axis (N, 3), stem_point (N, 3) mm, stem_px (N, 2) px} of an image's GT instances (NaN point
    and pixel for a model without a stem point)."""
    R = np.array([g["cam_R_m2c"] for g in gts], float).reshape(-1, 3, 3)
    t = np.array([g["cam_t_m2c"] for g in gts], float).reshape(-1, 3)
    p = np.array([models[g["obj_id"]].stem if g["obj_id"] in models and models[g["obj_id"]].stem is not None
                  else np.full(3, np.nan) for g in gts], float).reshape(-1, 3)
    point = stem.stem_point(R, t, p).reshape(-1, 3)
    return {"stem_axis": stem.stem_axis(R).reshape(-1, 3), "stem_point": point, "stem_px": stem.stem_pixel(K, point)}


def group_results(results) -> dict:
    """{(scene, im, obj): [rows sorted by decreasing score]}"""
    out: dict = {}
    for r in results:
        out.setdefault((r["scene_id"], r["im_id"], r["obj_id"]), []).append(r)
    for v in out.values():
        v.sort(key=lambda r: -r["score"])
    return out
