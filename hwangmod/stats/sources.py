"""The images the domain-gap report measures, with their fruit boxes and (where given) visible masks.

Both sides become :class:`LabelledImage` records: an image file and a ``labels(W, H)`` function that
returns ``(boxes, masks)`` for the decoded image size — boxes ``(N, 4)`` float ``[x1, y1, x2, y2]`` in
**pixel edges** (x2 = x1 + width; the box of pixel 0 alone is ``[0, 0, 1, 1]``), masks a list of ``N`` bool
``(H, W)`` arrays or None when the labels carry no masks.

* The synthetic side (:func:`dataset_images`): a BOP dataset; one fruit per GT instance with a non-empty
  visible mask (mask_visib), its box the mask's extent. Without mask_visib folders (another tool's dataset),
  boxes are ``bbox_visib`` of the instances with ``visib_fract > 0`` and there are no masks.
* The real side (:func:`real_images`): a folder of photos with
  - **COCO** instances files (``REAL/*.json`` or ``REAL/annotations/*.json``, e.g. ``hwangmod export coco``):
    ``bbox`` ``[x, y, w, h]`` (pixel edges), masks from ``segmentation`` (polygons or RLE, via pycocotools)
    when every annotation of an image has one; an image's ``file_name`` is looked up relative to the json's
    folder, REAL, REAL/S (for ``instances_S.json``), REAL/images and REAL/images/S; or
  - **YOLO** labels (when there is no COCO file): Ultralytics' layout (``.../images/x.jpg`` ↔
    ``.../labels/x.txt``) or a ``.txt`` beside each image; ``cls cx cy w h`` boxes or ``cls x1 y1 x2 y2 ...``
    polygons (normalised to [0, 1]; a polygon gives a mask, rasterised as Ultralytics does, and its box is
    that mask's extent where it covers a pixel). An image without
    a label file is a background image (no fruit).
  Every annotation is a fruit (crowd annotations too: ``hwangmod export coco`` marks barely visible fruit as
  crowd); class ids are not used.

Bad input is one :class:`~hwangmod.core.errors.HwangmodError` line naming the file: a missing folder, a COCO
file that is not JSON or not a COCO instances file, a box outside the image (1 px tolerance), a label file
without its image, an image the labels name but the folder lacks.
"""

from __future__ import annotations

import json
import os
from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hwangmod.bop import images, jsonio, layout
from hwangmod.core.boxes import mask_bbox
from hwangmod.core.errors import FormatError, HwangmodError

IMAGE_EXTS = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp")
BOX_TOLERANCE_PX = 1.0  # a box may overshoot the image by this much (labelling tools round)
NORM_TOLERANCE = 1e-3  # the same for YOLO's normalised coordinates

Labels = Callable[[int, int], tuple[np.ndarray, "list[np.ndarray] | None"]]


@dataclass(frozen=True)
class LabelledImage:
    """One image file and the function giving its ``(boxes, masks)`` for the decoded ``(W, H)``."""

    path: Path
    labels: Labels


def _no_boxes() -> np.ndarray:
    return np.zeros((0, 4), float)


def check_box(box, W: int, H: int, where, what: str) -> None:
    """Raise a one-line FormatError unless the pixel-edge box ``[x1, y1, x2, y2]`` has x2 ≥ x1, y2 ≥ y1 (a
    polygon one pixel thin may have no area) and lies inside the ``W × H`` image (within
    :data:`BOX_TOLERANCE_PX`)."""
    x1, y1, x2, y2 = (float(v) for v in box)
    t = BOX_TOLERANCE_PX
    if not (x2 >= x1 and y2 >= y1):
        raise FormatError(f"{what}: box [{x1:g}, {y1:g}, {x2:g}, {y2:g}] has x2 < x1 or y2 < y1", where)
    if x1 < -t or y1 < -t or x2 > W + t or y2 > H + t:
        raise FormatError(f"{what}: box [x1 {x1:g}, y1 {y1:g}, x2 {x2:g}, y2 {y2:g}] lies outside the {W}×{H} image",
                          where)


# ---------------------------------------------------------------- the synthetic side: a BOP dataset


def dataset_images(root, splits=None) -> list[LabelledImage]:
    """Every image of ``splits`` (default: all) of the BOP dataset ``root``, in split / scene / im_id order."""
    dl = layout.DatasetLayout(Path(root))
    out = []
    for split in dl.select_splits(splits):
        for sid in dl.scene_ids(split):
            sl = dl.scene(split, sid)
            gt = jsonio.load_scene_gt(sl.scene_gt, check_rotation=False)
            has_masks = sl.image_dir(layout.MASK_VISIB_DIR).is_dir()
            info = None
            if not has_masks:
                if not sl.scene_gt_info.exists():
                    raise HwangmodError(f"neither {layout.MASK_VISIB_DIR}/ nor {sl.scene_gt_info.name}: no visible "
                                        "fruit to measure", sl.dir)
                info = jsonio.load_scene_gt_info(sl.scene_gt_info)
            for im_id in sorted(gt):
                out.append(LabelledImage(sl.find_rgb(im_id), _bop_labels(sl, im_id, len(gt[im_id]), info)))
    return out


def _bop_labels(sl: layout.SceneLayout, im_id: int, n: int, info) -> Labels:
    """From the ``n`` visible masks, or (``info``: the scene's gt_info, given when there are no masks) boxes."""

    def labels(W: int, H: int):
        if info is None:
            boxes, masks = [], []
            for g in range(n):
                m = images.load_mask(sl.mask_visib(im_id, g), strict=False)
                b = mask_bbox(m)
                if b is not None:
                    boxes.append([b[0], b[1], b[2] + 1, b[3] + 1])
                    masks.append(m)
            return (np.array(boxes, float) if boxes else _no_boxes()), masks
        vis = [e for e in info.get(im_id, []) if e["visib_fract"] > 0 and e["bbox_visib"][2] >= 0]
        boxes = [[x, y, x + w + 1, y + h + 1] for x, y, w, h in (e["bbox_visib"] for e in vis)]
        return (np.array(boxes, float) if boxes else _no_boxes()), None

    return labels


# ---------------------------------------------------------------- the real side: COCO or YOLO


def real_images(real) -> tuple[list[LabelledImage], str]:
    """(images, "COCO" | "YOLO") of the folder ``real`` (or one COCO json file); see the module docstring.
    A json file that is JSON but not COCO instances (a tool's metadata) is passed over, unless nothing else
    in the folder has labels; one that is not JSON at all is an error."""
    real = Path(real)
    if real.is_file() and real.suffix.lower() == ".json":
        return coco_images(real, real.parent, load_coco(real)), "COCO"
    if not real.is_dir():
        raise HwangmodError("real-image folder not found", real)
    found, other = [], []
    for c in sorted([*real.glob("*.json"), *(real / "annotations").glob("*.json")]):
        doc = load_coco(c, strict=False)
        (found if doc is not None else other).append((c, doc))
    if found:
        return [im for c, doc in found for im in coco_images(c, real, doc)], "COCO"
    out = yolo_images(real)
    if not out:
        if other:
            load_coco(other[0][0])  # raises: why the json there is not COCO
        raise HwangmodError("no images found (looked for COCO json in the folder and annotations/, and for "
                            f"{'/'.join(IMAGE_EXTS)} images with YOLO .txt labels)", real)
    return out, "YOLO"


def load_coco(path: Path, strict: bool = True) -> dict | None:
    """The COCO instances file as a dict; one-line FormatError when it is not JSON, or (``strict``; else
    None) when it is JSON but not COCO instances."""
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError:
        raise FormatError("not a COCO json file (not UTF-8 text)", path) from None
    except json.JSONDecodeError as exc:
        raise FormatError(f"not a COCO json file: not JSON ({exc.msg} at line {exc.lineno} column {exc.colno})",
                          path) from None
    if not isinstance(doc, dict) or not isinstance(doc.get("images"), list) or \
            not isinstance(doc.get("annotations"), list):
        if not strict:
            return None
        raise FormatError('not a COCO instances file (needs "images" and "annotations" lists)', path)
    return doc


def coco_images(path: Path, real: Path, doc: dict) -> list[LabelledImage]:
    """The images of the COCO instances ``doc`` (read from ``path``; file names looked up as documented)."""
    anns = defaultdict(list)
    for k, a in enumerate(doc["annotations"]):
        if not isinstance(a, dict) or "image_id" not in a or "bbox" not in a:
            raise FormatError(f'annotation #{k}: needs "image_id" and "bbox"', path)
        anns[a["image_id"]].append(a)
    split = path.stem.removeprefix("instances_")
    bases = [path.parent, real, real / split, real / "images", real / "images" / split]
    out = []
    for k, im in enumerate(doc["images"]):
        try:
            name, iid, W, H = str(im["file_name"]), im["id"], int(im["width"]), int(im["height"])
        except (KeyError, TypeError, ValueError):
            raise FormatError(f'image #{k}: needs "id", "file_name", "width" and "height"', path) from None
        file = next((b / name for b in bases if (b / name).is_file()), None)
        if file is None:
            raise FormatError(f"image {name!r} (id {iid}) not found in {', '.join(str(b) for b in bases[:3])}, ...",
                              path)
        boxes = []
        for a in anns.get(iid, []):
            try:
                x, y, w, h = (float(v) for v in a["bbox"])
            except (TypeError, ValueError):
                raise FormatError(f"annotation {a.get('id')}: bbox must be 4 numbers [x, y, w, h], got {a['bbox']!r}",
                                  path) from None
            boxes.append([x, y, x + w, y + h])
            check_box(boxes[-1], W, H, path, f"annotation {a.get('id')} of {name}")
        out.append(LabelledImage(file, _coco_labels(path, name, W, H, np.array(boxes, float).reshape(-1, 4),
                                                    [a.get("segmentation") for a in anns.get(iid, [])])))
    return out


def _coco_labels(path, name, W0, H0, boxes, segms) -> Labels:
    def labels(W: int, H: int):
        if (W, H) != (W0, H0):
            raise FormatError(f"image {name!r} is {W}×{H} but the file declares {W0}×{H0}", path)
        if not segms or not all(segms):
            return boxes, None
        return boxes, [segm_mask(s, H, W, path) for s in segms]

    return labels


def segm_mask(segm, H: int, W: int, where=None) -> np.ndarray:
    """A COCO ``segmentation`` (polygons, uncompressed or compressed RLE) as a bool ``(H, W)`` mask."""
    from pycocotools import mask as mask_util

    try:
        if isinstance(segm, list):
            rle = mask_util.merge(mask_util.frPyObjects(segm, H, W))
        elif isinstance(segm.get("counts"), list):
            rle = mask_util.frPyObjects(segm, H, W)
        else:
            rle = {"size": segm["size"], "counts": segm["counts"].encode("ascii") if isinstance(segm["counts"], str)
                   else segm["counts"]}
        m = mask_util.decode(rle)
    except (TypeError, ValueError, KeyError, AttributeError, IndexError) as exc:
        raise FormatError(f"a segmentation that pycocotools cannot read ({exc})", where) from None
    if m.shape[:2] != (H, W):
        raise FormatError(f"a segmentation of size {m.shape[1]}×{m.shape[0]} on a {W}×{H} image", where)
    return m.reshape(H, W) > 0


def label_path_of(image: Path) -> Path:
    """Ultralytics' rule: the last ``/images/`` of the path becomes ``/labels/``, the suffix ``.txt``."""
    s = str(image)
    sa, sb = f"{os.sep}images{os.sep}", f"{os.sep}labels{os.sep}"
    if sa in s:
        return Path(sb.join(s.rsplit(sa, 1))).with_suffix(".txt")
    return image.with_suffix(".txt")


def yolo_images(real: Path) -> list[LabelledImage]:
    ims = sorted(p for p in real.rglob("*") if p.suffix.lower() in IMAGE_EXTS and p.is_file())
    pairs = [(p, _label_file(p)) for p in ims]
    claimed = {t for _, t in pairs}
    img_dirs = {p.parent for p in ims}
    for t in sorted(real.rglob("*.txt")):
        is_label = "labels" in t.relative_to(real).parts[:-1] or t.parent in img_dirs
        if is_label and t not in claimed:
            raise HwangmodError(f"a YOLO label file without its image (no {t.stem}{{{','.join(IMAGE_EXTS)}}} in the "
                                "matching images/ folder or beside it)", t)
    return [LabelledImage(p, _yolo_labels(t)) for p, t in pairs]


def _label_file(image: Path) -> Path:
    """The image's label file: Ultralytics' labels/ twin where it exists, else the .txt beside the image."""
    lp = label_path_of(image)
    return lp if lp.is_file() else image.with_suffix(".txt")


def _yolo_labels(txt: Path) -> Labels:
    """Parsed (and checked) now, so a bad label file fails before anything is measured."""
    rows = read_yolo(txt) if txt.is_file() else []

    def labels(W: int, H: int):
        if not rows:
            return _no_boxes(), None
        scale = [W, H, W, H]
        boxes = np.array([nb for nb, _ in rows], float) * scale
        if any(xy is None for _, xy in rows):
            return boxes, None
        masks = [_poly_mask(xy, W, H) for _, xy in rows]
        for k, m in enumerate(masks):  # the box of the pixels the polygon covers, as on the synthetic side
            b = mask_bbox(m)
            if b is not None:
                boxes[k] = [b[0], b[1], b[2] + 1, b[3] + 1]
        return boxes, masks

    return labels


def read_yolo(txt: Path) -> list[tuple[np.ndarray, np.ndarray | None]]:
    """[(normalised box [x1, y1, x2, y2], polygon (K, 2) or None)] of a YOLO label file; class ids ignored."""
    rows = []
    for i, line in enumerate(txt.read_text(encoding="utf-8", errors="replace").splitlines(), 1):
        tok = line.split()
        if not tok:
            continue
        try:
            v = np.array([float(x) for x in tok[1:]])
        except ValueError:
            raise FormatError(f"line {i}: not numbers: {line.strip()[:60]!r}", txt) from None
        if len(v) == 4:
            cx, cy, w, h = v
            nb, xy = np.array([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2]), None
        elif len(v) >= 6 and len(v) % 2 == 0:
            xy = v.reshape(-1, 2)
            nb = np.array([*xy.min(0), *xy.max(0)])
        else:
            raise FormatError(f"line {i}: expected 'cls cx cy w h' or a polygon 'cls x1 y1 x2 y2 x3 y3 ...', got "
                              f"{len(tok)} values", txt)
        if not np.all(np.isfinite(nb)) or nb.min() < -NORM_TOLERANCE or nb.max() > 1 + NORM_TOLERANCE:
            raise FormatError(f"line {i}: box [{', '.join(f'{x:g}' for x in nb)}] lies outside the image "
                              "(YOLO coordinates are normalised to [0, 1])", txt)
        if nb[2] < nb[0] or nb[3] < nb[1]:
            raise FormatError(f"line {i}: a box with negative width or height", txt)
        rows.append((nb, xy))
    return rows


def _poly_mask(xy: np.ndarray, W: int, H: int) -> np.ndarray:
    """Ultralytics' ``polygon2mask``: coordinates × (W, H), truncated to int32, ``cv2.fillPoly``."""
    import cv2

    m = np.zeros((H, W), np.uint8)
    cv2.fillPoly(m, [(xy * [W, H]).astype(np.int32)], 1)
    return m > 0
