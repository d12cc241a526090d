"""What every exporter shares: which scenes and images, the train/val assignment by scene, the output
folder rule (empty, or ``--force``), copying or linking files, and the instances an export keeps.

An image's export name (its *key*) is ``<split>_<scene_id:06d>_<im_id:06d>``: unique over a dataset, no dots
(WebDataset keys end at the first dot), and it names the source image. Boxes follow :mod:`hwangmod.core.boxes`;
``visible_box`` turns BOP's ``bbox_visib`` into the pixel-edge box ``[x1, y1, x2, y2]`` (``x2 = x + w + 1``).
"""

from __future__ import annotations

import os
import shutil
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hwangmod.bop import layout
from hwangmod.bop.dataset import SceneData, dataset_classes, load_scene
from hwangmod.core.classes import CLASS_ORDER, ClassMap
from hwangmod.core.errors import HwangmodError

TRAIN, VAL = "train", "val"


@dataclass(frozen=True)
class Instance:
    """One GT instance of an image: its gt_id, scene_gt entry and scene_gt_info entry."""

    gt_id: int
    gt: dict
    info: dict

    @property
    def obj_id(self) -> int:
        return int(self.gt["obj_id"])

    @property
    def visib_fract(self) -> float:
        return float(self.info["visib_fract"])


@dataclass(frozen=True)
class ImageRecord:
    """One image of a scene with its annotations (a view over :class:`SceneData`)."""

    split: str
    scene: SceneData
    im_id: int

    @property
    def layout(self) -> layout.SceneLayout:
        return self.scene.layout

    @property
    def scene_id(self) -> int:
        return self.scene.layout.scene_id

    @property
    def key(self) -> str:
        return image_key(self.split, self.scene_id, self.im_id)

    @property
    def camera(self) -> dict:
        return self.scene.camera[self.im_id]

    @property
    def rgb(self) -> Path:
        return self.layout.find_rgb(self.im_id)

    def instances(self, min_visib: float = 0.0) -> list[Instance]:
        """Instances with at least one visible pixel and ``visib_fract >= min_visib``, in gt_id order."""
        out = []
        for g, (e, i) in enumerate(zip(self.scene.gt[self.im_id], self.scene.gt_info[self.im_id])):
            if i["px_count_visib"] > 0 and i["visib_fract"] >= min_visib:
                out.append(Instance(g, e, i))
        return out


def rgb_problem(path: Path) -> str | None:
    """Why an rgb file cannot be exported (missing, empty, truncated, a damaged PNG chunk, an unreadable
    header: :func:`hwangmod.bop.images.damage` and ``header_size``), or None."""
    from hwangmod.bop import images
    from hwangmod.core.errors import FormatError

    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        return f"cannot read ({exc.strerror})"
    why = images.damage(data) if data else "empty file"
    if why is None:
        try:
            images.header_size(path)
        except FormatError as exc:
            why = exc.message
    return why


def image_key(split: str, scene_id: int, im_id: int) -> str:
    return f"{split}_{layout.scene_name(scene_id)}_{int(im_id):06d}"


def visible_box(info: dict) -> tuple[int, int, int, int]:
    """BOP ``bbox_visib`` ``[x, y, w, h]`` (w = x2 - x1) as the pixel-edge box (x1, y1, x2 + 1, y2 + 1)."""
    x, y, w, h = (int(v) for v in info["bbox_visib"])
    return x, y, x + w + 1, y + h + 1


def export_class_names(classes: ClassMap) -> list[str]:
    """The class list an export writes, position = class index (YOLO ``cls``, COCO ``category_id - 1``).

    A citrus map (every class ripe or unripe: hwangmod's datasets, or a classes.json that says so) gives
    :data:`~hwangmod.core.classes.CLASS_ORDER` whole (ripe 0, unripe 1, the paper's index, both listed even
    when one is absent). Otherwise the dataset's own names (:meth:`ClassMap.names`: the citrus classes
    present first, in that order, then every other class, e.g. classes.json's "lemon" and "leaf_marker", by
    its smallest obj_id); an obj_id without a class is a class of its own named ``obj_XXXXXX``
    (:func:`hwangmod.bop.dataset.classes_for`), so a dataset without classes.json whose models are
    numbered 1..N gets class index obj_id - 1 and COCO category id = obj_id, as the BOP toolkit's
    scene_gt_coco."""
    return list(CLASS_ORDER) if classes.is_citrus else classes.names()


class Source:
    """A dataset opened for export: its layout, classes and the (split, scene_id) pairs selected. cam_R_m2c
    are read with the ``nearest`` rule (:mod:`hwangmod.bop.rotations`): another tool's rounded
    near-rotations are replaced by the nearest rotation, and :meth:`warn` says how many."""

    def __init__(self, dataset, splits=None, need_masks: bool = True):
        self.dl = layout.DatasetLayout(dataset)
        self.splits = self.dl.select_splits(splits)
        self.classes: ClassMap = dataset_classes(self.dl.root)
        self.class_names = export_class_names(self.classes)
        self.scenes = [(s, sid) for s in self.splits for sid in self.dl.scene_ids(s)]
        self.fixes: dict[tuple[str, int], tuple[int, float]] = {}
        self.skipped: dict[Path, str] = {}  # rgb files that do not decode -> why
        if need_masks:
            self.require_masks()

    def require_masks(self) -> None:
        """Raise one line naming the first selected scene without its mask/ or mask_visib/ folder."""
        for s, sid in self.scenes:
            if not self.has_masks(s, sid):
                sl = self.dl.scene(s, sid)
                kind = next(k for k in (layout.MASK_DIR, layout.MASK_VISIB_DIR) if not sl.image_dir(k).is_dir())
                raise HwangmodError(f"no {kind}/ folder: this export needs the dataset's masks", sl.dir)

    def has_masks(self, split: str, scene_id: int) -> bool:
        """Whether the scene has its mask/ and mask_visib/ folders (another tool's dataset may have neither)."""
        sl = self.dl.scene(split, scene_id)
        return all(sl.image_dir(k).is_dir() for k in (layout.MASK_DIR, layout.MASK_VISIB_DIR))

    def load(self, split: str, scene_id: int) -> SceneData:
        sc = load_scene(self.dl.scene(split, scene_id), rotations="nearest")
        if sc.gt_info is None:  # pragma: no cover - load_scene raises for a missing file
            raise HwangmodError("scene_gt_info is missing", sc.layout.dir)
        n, worst = sc.rotation_fixes()
        if n:
            self.fixes[(split, scene_id)] = (n, worst)
        return sc

    def warn(self) -> None:
        """What the export changed or left out, as warnings (``warnings.warn``; the CLI prints them): the
        images skipped as undecodable (:meth:`warn_skipped`), and the near-rotations replaced by their
        nearest rotation."""
        self.warn_skipped()
        if self.fixes:
            import warnings

            n = sum(v[0] for v in self.fixes.values())
            worst = max(v[1] for v in self.fixes.values())
            warnings.warn(f"{n} cam_R_m2c in {len(self.fixes)} scenes were replaced by their nearest rotation "
                          f"(off a rotation by up to {worst:.3g})", stacklevel=2)

    def images(self, split: str, scene_id: int) -> list[ImageRecord]:
        """The scene's images whose rgb file is whole (:meth:`rgb_problem`); the others are skipped, counted
        and named by :meth:`warn_skipped` (never copied into an export)."""
        sc = self.load(split, scene_id)
        out = []
        for im in sc.im_ids:
            rec = ImageRecord(split, sc, im)
            why = rgb_problem(rec.rgb)
            if why is None:
                out.append(rec)
            else:
                self.skipped.setdefault(rec.rgb, why)
        return out

    def warn_skipped(self) -> None:
        """One warning naming how many images were skipped because their rgb file does not decode."""
        if self.skipped:
            import warnings

            (p, why), n = next(iter(self.skipped.items())), len(self.skipped)
            warnings.warn(f"{n} images skipped: their rgb file does not decode (first: {p}: {why})", stacklevel=2)

    def class_index(self, obj_id: int) -> int:
        """The export's class index of ``obj_id`` (:func:`export_class_names`)."""
        if int(obj_id) in self.classes:
            return self.class_names.index(self.classes[obj_id])
        raise HwangmodError(f"obj_id {obj_id} has no class (see classes.json)", self.dl.root)

    def count_images(self) -> int:
        return sum(len(self.load(s, sid).im_ids) for s, sid in self.scenes)


def assign_parts(scenes, holdout: float, seed: int) -> dict[tuple[str, int], str]:
    """{(split, scene_id): "train" | "val"}: a seeded ``holdout`` fraction of the scenes (rounded, at least
    one when holdout > 0 and there are two scenes or more) goes to val. Whole scenes, never single images,
    so the views of one scene never straddle the two parts."""
    if not 0.0 <= holdout < 1.0:
        raise HwangmodError(f"the held-out fraction must be in [0, 1), got {holdout}")
    scenes = list(scenes)
    n_val = int(round(holdout * len(scenes)))
    if holdout > 0 and n_val == 0 and len(scenes) >= 2:
        n_val = 1
    order = np.random.default_rng(seed).permutation(len(scenes))
    val = {scenes[i] for i in order[:n_val]}
    return {sc: (VAL if sc in val else TRAIN) for sc in scenes}


def prepare_out(out, owned, force: bool, dataset: Path) -> Path:
    """Create ``out``; refuse a folder that is not empty unless ``force``, which first removes the entries
    ``owned`` (the names this exporter writes at the top of ``out``) and keeps anything else."""
    out = Path(out)
    ds = Path(dataset).resolve()
    if out.resolve() == ds or ds in out.resolve().parents:
        raise HwangmodError("the output folder must not be the dataset or inside it", out)
    if out.exists() and not out.is_dir():
        raise HwangmodError("output exists and is not a folder", out)
    if out.is_dir() and any(out.iterdir()):
        if not force:
            raise HwangmodError("output folder is not empty (use --force to overwrite it)", out)
        for name in owned:
            p = out / name
            if p.is_dir() and not p.is_symlink():
                shutil.rmtree(p)
            elif p.exists() or p.is_symlink():
                p.unlink()
    out.mkdir(parents=True, exist_ok=True)
    return out


def place(src: Path, dst: Path, link: bool) -> None:
    """Copy ``src`` to ``dst``, or with ``link`` hard-link it (a symlink to its absolute path where a hard
    link is impossible, e.g. across file systems)."""
    if link:
        try:
            os.link(src, dst)
            return
        except OSError:
            os.symlink(Path(src).resolve(), dst)
            return
    shutil.copyfile(src, dst)


def progress(total: int, desc: str):
    """A tqdm bar on stderr when it is a terminal (images done, images/s, ETA), else a silent counter."""
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="img", disable=not sys.stderr.isatty(), leave=False)


def yaml_scalar(v) -> str:
    """A YAML 1.1 scalar that PyYAML reads back as the same value: floats always carry a dot and, with an
    exponent, its sign (``1e-05`` would load as a string), via repr so they round-trip exactly."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        s = repr(float(v))
        if s in ("inf", "-inf", "nan"):
            return {"inf": ".inf", "-inf": "-.inf", "nan": ".nan"}[s]
        mant, _, exp = s.partition("e")
        if "." not in mant:
            mant += ".0"
        return f"{mant}e{exp}" if exp else mant
    s = str(v)
    return s if s.replace("_", "").replace("-", "").isalnum() else '"' + s.replace('"', '\\"') + '"'


def yaml_value(v) -> str:
    if isinstance(v, (list, tuple, np.ndarray)):
        return "[" + ", ".join(yaml_scalar(x) for x in v) + "]"
    return yaml_scalar(v)
