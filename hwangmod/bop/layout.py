"""BOP-scenewise dataset layout: every file and folder name of a dataset (6-digit ids, mask names, rgb
extension per split). No other module spells a BOP file name; callers ask a layout for the path."""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

SCENE_DIR_RE = re.compile(r"^\d{6}$")
IMAGE_RE = re.compile(r"^(\d{6})\.(png|jpg)$")
MASK_RE = re.compile(r"^(\d{6})_(\d{6})\.png$")

VALID_POSES_TXT = "valid_poses.txt"
VALID_POSES_SUMMARY = "valid_poses_summary.json"
SCENE_CAMERA = "scene_camera.json"
SCENE_GT = "scene_gt.json"
SCENE_GT_INFO = "scene_gt_info.json"
SCENE_GT_COCO = "scene_gt_coco.json"
CAMERA_JSON = "camera.json"
CAMERA_CALIBRATION = "camera_calibration.json"
MODELS_INFO = "models_info.json"
MODEL_KINDS = ("models", "models_eval")  # the model folders of a dataset (models_eval optional)
MODELS, MODELS_EVAL = MODEL_KINDS
MERGE_MANIFEST = "merge_manifest.json"  # hwangmod merge: where each scene came from
MIX_MANIFEST = "mix_manifest.json"  # hwangmod mix, in the split: where each image came from
SPLIT_MANIFEST = "split_manifest.json"  # hwangmod split, in each part: where each scene came from
SCENE_SPEC = "scene_spec.json"
SCENE_TRACKS = "scene_tracks.json"
SCENE_LABELS = "scene_labels.json"  # hwangmod annotate: each labelled image's source name and 2D-3D point pairs
LABEL_STATUS = "label_status.json"  # hwangmod annotate ui, in the split: images marked skipped
TARGETS_BOP19 = "test_targets_bop19.json"
TARGETS_BOP24 = "test_targets_bop24.json"
DATASET_INFO = "dataset_info.md"  # BOP's free-text description at the dataset root (optional)
CLASSES_JSON = "classes.json"  # hwangmod: {obj_id: "ripe"|"unripe"} at the root (and in a job's models folder)
# the files each level of a dataset may hold (validate warns about any other non-hidden file there)
ROOT_FILES = (CAMERA_JSON, CAMERA_CALIBRATION, CLASSES_JSON, DATASET_INFO, MERGE_MANIFEST, TARGETS_BOP19, TARGETS_BOP24)
SPLIT_FILES = (VALID_POSES_SUMMARY, MIX_MANIFEST, SPLIT_MANIFEST, LABEL_STATUS)
SCENE_FILES = (SCENE_CAMERA, SCENE_GT, SCENE_GT_INFO, SCENE_GT_COCO, VALID_POSES_TXT, SCENE_SPEC, SCENE_TRACKS,
               SCENE_LABELS)


IMAGE_DIRS = ("rgb", "depth", "depth_noisy", "mask", "mask_visib", "gray")  # image folders of a scene
RGB_DIR, DEPTH_DIR, DEPTH_NOISY_DIR, MASK_DIR, MASK_VISIB_DIR, GRAY_DIR = IMAGE_DIRS
PHOTO_DIRS = (RGB_DIR, GRAY_DIR)  # the camera images: colour (rgb/) and, for gray sensors, gray/ (BOP's ITODD)


def is_pbr_split(split: str) -> bool:
    """The toolkit's rule: rgb is .jpg only when the split type is 'pbr' (train_pbr, ...)."""
    return split.split("_")[-1] == "pbr" if "_" in split else split == "pbr"


def eval_models_beside(models_dir) -> Path:
    """The models_eval/ folder that belongs to a models/ folder: its sibling (the dataset layout)."""
    return Path(models_dir).parent / MODELS_EVAL


def model_name(obj_id: int) -> str:
    return f"obj_{int(obj_id):06d}.ply"


def scene_name(scene_id: int) -> str:
    return f"{int(scene_id):06d}"


def image_name(im_id: int, ext: str = "png") -> str:
    return f"{int(im_id):06d}.{ext}"


def mask_name(im_id: int, gt_id: int) -> str:
    return f"{int(im_id):06d}_{int(gt_id):06d}.png"


@dataclass(frozen=True)
class DatasetLayout:
    """Paths of one dataset folder (``root``: the folder holding camera.json, models/ and splits)."""

    root: Path

    def __post_init__(self):
        object.__setattr__(self, "root", Path(self.root))

    @property
    def camera(self) -> Path:
        return self.root / CAMERA_JSON

    @property
    def camera_calibration(self) -> Path:
        """Distortion beside camera.json (hwangmod's own file for real images; BOP has no distortion)."""
        return self.root / CAMERA_CALIBRATION

    @property
    def classes(self) -> Path:
        """hwangmod's class map (obj_id -> ripe/unripe); absent: obj 1 ripe, obj 2 unripe."""
        return self.root / CLASSES_JSON

    def models_dir(self, kind: str = MODELS) -> Path:
        return self.root / kind

    def model(self, obj_id: int, kind: str = MODELS) -> Path:
        return self.root / kind / model_name(obj_id)

    def models_info(self, kind: str = MODELS) -> Path:
        return self.root / kind / MODELS_INFO

    def split_dir(self, split: str) -> Path:
        return self.root / split

    def valid_poses_summary(self, split: str) -> Path:
        return self.root / split / VALID_POSES_SUMMARY

    def label_status(self, split: str) -> Path:
        """hwangmod annotate ui's record of the images marked skipped in ``split``."""
        return self.root / split / LABEL_STATUS

    def targets(self, version: str = "bop19") -> Path:
        return self.root / (TARGETS_BOP19 if version == "bop19" else TARGETS_BOP24)

    @property
    def merge_manifest(self) -> Path:
        """hwangmod's record of a merged dataset: {split: {new scene id: {source, scene_id}}}."""
        return self.root / MERGE_MANIFEST

    def scene(self, split: str, scene_id: int) -> SceneLayout:
        return SceneLayout(self.root / split / scene_name(scene_id), split)

    def splits(self) -> list[str]:
        """Folders that look like splits: contain at least one 6-digit scene folder."""
        if not self.root.is_dir():
            return []
        out = []
        for d in sorted(self.root.iterdir()):
            if d.is_dir() and not d.name.startswith(("models", ".")):
                if any(SCENE_DIR_RE.match(s.name) and s.is_dir() for s in d.iterdir()):
                    out.append(d.name)
        return out

    def require_split(self, split: str) -> None:
        """Raise a one-line HwangmodError unless the dataset exists and has this split."""
        from hwangmod.core.errors import HwangmodError

        if not self.root.is_dir():
            raise HwangmodError("dataset folder not found", self.root)
        have = self.splits()
        if split not in have:
            raise HwangmodError(f"split {split!r} not found (have: {', '.join(have) or 'none'})", self.root)

    def select_splits(self, splits=None) -> list[str]:
        """``splits`` after :meth:`require_split` on each, or every split when None/empty; raises a one-line
        HwangmodError when there is no split at all (validate and stats select splits with it)."""
        from hwangmod.core.errors import HwangmodError

        if splits:
            for s in splits:
                self.require_split(s)
            return list(splits)
        if not self.root.is_dir():
            raise HwangmodError("dataset folder not found", self.root)
        have = self.splits()
        if not have:
            raise HwangmodError("no split with 6-digit scene folders found: not a BOP dataset?", self.root)
        return have

    def scene_ids(self, split: str) -> list[int]:
        d = self.split_dir(split)
        if not d.is_dir():
            return []
        return sorted(int(s.name) for s in d.iterdir() if s.is_dir() and SCENE_DIR_RE.match(s.name))


def _in_scene(name: str, doc: str = "") -> property:
    """A SceneLayout property: the path of file ``name`` in the scene folder."""
    return property(lambda self: self.dir / name, doc=f"``<scene>/{name}``" + (f": {doc}" if doc else ""))


@dataclass(frozen=True)
class SceneLayout:
    """Paths inside one scene folder ``<split>/<scene_id:06d>/``."""

    dir: Path
    split: str

    def __post_init__(self):
        object.__setattr__(self, "dir", Path(self.dir))

    @property
    def scene_id(self) -> int:
        return int(self.dir.name)

    @property
    def rgb_ext(self) -> str:
        return "jpg" if is_pbr_split(self.split) else "png"

    def json(self, name: str) -> Path:
        return self.dir / name

    scene_camera = _in_scene(SCENE_CAMERA)
    scene_gt = _in_scene(SCENE_GT)
    scene_gt_info = _in_scene(SCENE_GT_INFO)
    scene_gt_coco = _in_scene(SCENE_GT_COCO)

    valid_poses = _in_scene(VALID_POSES_TXT)
    scene_spec = _in_scene(SCENE_SPEC, "hwangmod's sampled SceneSpec (re-renderable), beside the BOP files")
    scene_tracks = _in_scene(SCENE_TRACKS, "track ids of a sequence scene (hwangmod's tracking ground truth)")
    scene_labels = _in_scene(SCENE_LABELS, "a labelled real image's source file name and 2D-3D point pairs")

    def image_dir(self, kind: str) -> Path:
        """One of :data:`IMAGE_DIRS` (rgb, depth, depth_noisy, mask, mask_visib)."""
        return self.dir / kind

    def rgb(self, im_id: int) -> Path:
        return self.dir / RGB_DIR / image_name(im_id, self.rgb_ext)

    def find_rgb(self, im_id: int) -> Path:
        """The rgb file as the toolkit looks for it: .jpg first, then .png."""
        return self.find_photo(RGB_DIR, im_id)

    def find_photo(self, kind: str, im_id: int) -> Path:
        """The image of ``kind`` (:data:`PHOTO_DIRS`: rgb, gray) as the toolkit looks for it: .jpg first,
        then .png (the split's extension when neither exists)."""
        for ext in ("jpg", "png"):
            p = self.dir / kind / image_name(im_id, ext)
            if p.exists():
                return p
        return self.dir / kind / image_name(im_id, self.rgb_ext)

    def depth(self, im_id: int, noisy: bool = False) -> Path:
        return self.dir / (DEPTH_NOISY_DIR if noisy else DEPTH_DIR) / image_name(im_id, "png")

    def mask(self, im_id: int, gt_id: int) -> Path:
        return self.dir / MASK_DIR / mask_name(im_id, gt_id)

    def mask_visib(self, im_id: int, gt_id: int) -> Path:
        return self.dir / MASK_VISIB_DIR / mask_name(im_id, gt_id)
