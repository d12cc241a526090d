"""What the checkers share, as one object per level instead of long argument lists.

* :class:`RunContext` — per split, sent once to every worker: camera.json, the obj_ids and model points,
  the options (``sample``, ``depth_tol`` in mm), the split's ``min_visib_fract`` and ``exact`` (hwangmod
  wrote the dataset, :mod:`hwangmod.bop.provenance`: its exact rules apply, else the toolkit's);
* :class:`SceneContext` — one scene: its layout, its JSON (:class:`hwangmod.bop.dataset.SceneData`), the
  image ids whose JSON agrees, and the finding sink;
* :class:`ImageContext` — one image: ``K`` (px), size ``(W, H)``, the raw depth PNG and depth in mm;
* :class:`Instance` — one GT instance of an image: pose, gt_info record, both masks and their boxes.

Units as in the BOP files: mm, OpenCV camera frame, pixel centres at integer coordinates. Boxes are
inclusive ``(x1, y1, x2, y2)`` (:func:`hwangmod.core.boxes.mask_bbox`), None for an empty mask.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hwangmod.bop.dataset import SceneData
from hwangmod.bop.layout import SceneLayout
from hwangmod.core.classes import ClassMap
from hwangmod.validate.report import Finding, Sink


@dataclass
class ModelData:
    """What the image checks need of a model: points for projection, the mesh to re-rasterise, diameter."""

    points: np.ndarray  # (<= PROJ_POINTS, 3) mm, model frame
    vertices: np.ndarray  # (N, 3) float64 mm, model frame: models/ (the renderer's mesh)
    faces: np.ndarray  # (M, 3) int64 vertex indices
    orientation: int  # +1 / -1 closed with outward / inward winding, 0 open or mixed (spans.orientation)
    face_normals: np.ndarray  # (M, 3) (v1 - v0) x (v2 - v0), model frame, unnormalised
    face_offsets: np.ndarray  # (M,) face_normals . v0 (mm^3)
    diameter: float  # mm


@dataclass
class RunContext:
    root: Path
    camera: dict | None  # camera.json (None when unreadable: sizes are then taken from the images)
    obj_ids: ClassMap  # obj_ids of models/models_info with their classes (classes.json or the default)
    models: dict[int, ModelData]
    sample: int | None  # images checked per scene (None: all)
    depth_tol: float  # mm, per-pixel |depth - model depth| at visible pixels (plus depth_scale / 2)
    min_visib_fract: float  # the split's valid-poses threshold
    exact: bool = True  # hwangmod's dataset: its exact rules (else the BOP toolkit's tolerant ones)


@dataclass
class SceneContext:
    run: RunContext
    sl: SceneLayout
    data: SceneData
    sink: Sink
    im_ids: list[int] = field(default_factory=list)  # images whose three JSON files agree
    absent: frozenset = frozenset()  # optional image folders (depth, mask, mask_visib) this scene lacks
    photos: tuple = ("rgb",)  # its camera-image folders: rgb/ and / or gray/ (set by files.check_files)

    @property
    def has_depth(self) -> bool:
        return "depth" not in self.absent

    @property
    def has_masks(self) -> bool:
        return not ({"mask", "mask_visib"} & self.absent)

    @property
    def cams(self) -> dict[int, dict]:
        return self.data.camera

    @property
    def gt(self) -> dict[int, list[dict]]:
        return self.data.gt

    @property
    def info(self) -> dict[int, list[dict]] | None:
        """scene_gt_info by image; None when another tool's scene has none (the checks needing it skip)."""
        return self.data.gt_info


@dataclass
class ImageContext:
    scene: SceneContext
    im_id: int
    K: np.ndarray  # 3x3 px
    size: tuple[int, int]  # (W, H) px
    depth_raw: np.ndarray | None  # (H, W) uint16 as stored (0 = invalid); None: the scene has no depth/
    depth_mm: np.ndarray | None  # (H, W) float32, depth_raw * depth_scale
    depth_path: Path

    @property
    def sl(self) -> SceneLayout:
        return self.scene.sl

    @property
    def sink(self) -> Sink:
        return self.scene.sink


@dataclass
class Instance:
    gt_id: int
    gt: dict  # scene_gt record: obj_id, cam_R_m2c, cam_t_m2c (mm)
    info: dict | None  # scene_gt_info record (None: the scene has no scene_gt_info, another tool's dataset)
    mask: np.ndarray  # (H, W) bool, amodal silhouette in the image
    visib: np.ndarray  # (H, W) bool, visible part
    box: tuple | None  # of ``mask``
    box_visib: tuple | None  # of ``visib``
    mask_path: Path
    visib_path: Path


@dataclass
class SceneResult:
    findings: list[Finding]
    images: int
    images_checked: int
    instances_checked: int
    visib: dict  # {im_id: [(obj_id, visib_fract)]} for split-level checks
    ok: bool
    tallies: dict = field(default_factory=dict)  # Sink.tally counters, summed per split by the runner
    made_with: dict | None = None  # the scene's made_with record (hwangmod's rendered scenes), for the versions check
