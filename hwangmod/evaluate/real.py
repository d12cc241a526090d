"""Real photos with COCO boxes: class-agnostic detection recall, precision and AP50, the predicted ripeness
distribution, and a contact sheet (``hwangmod e2e --real-test DIR``).

DIR holds one COCO instances file -- ``DIR/annotations/instances_S.json`` with the photos in ``DIR/S/``
(the layout ``hwangmod export coco`` writes), or a single ``DIR/*.json`` with the photos beside it or in
``DIR/images/``. Boxes: COCO ``bbox`` [x, y, w, h] in pixel edges; ``iscrowd = 1`` boxes (export's
visib < 0.1 fruit) are neither required nor counted against a detection. Masks and depth, if the folder
has them, are not used: photos are taken as RGB, so the model that runs on them is an RGB one. The
intrinsics of a photo are its record's ``cam_K`` when present (``export coco --pose``), else the default
D435 colour camera (fx = fy = 615 at 640 px, scaled; principal point at the centre): a box does not
depend on them, only the poses do.

Detections come as per photo [(obj_id, score, [x1, y1, x2, y2])] in hwangmod's box convention (pixel
centres, :mod:`hwangmod.core.boxes`), converted to COCO's [x1, y1, x2 - x1 + 1, y2 - y1 + 1].
Recall / precision: every detection given (the predictor's score threshold), greedy in decreasing score
to the unmatched non-crowd box of highest IoU >= 0.5 (pycocotools' IoU); a detection on a crowd box is
ignored. AP50: pycocotools' COCOeval, bbox, ``useCats = 0`` (class-agnostic), IoU 0.5, 101-point
interpolated precision, up to 100 detections per photo.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hwangmod.core.classes import class_name
from hwangmod.core.errors import HwangmodError
from hwangmod.core.geometry import intrinsics

MATCH_IOU = 0.5
D435_F_AT_640 = 615.0


@dataclass
class Photo:
    id: int
    path: Path
    width: int
    height: int
    K: np.ndarray
    boxes: np.ndarray  # (N, 4) COCO [x, y, w, h] px (pixel edges)
    crowd: np.ndarray  # (N,) bool
    categories: list = field(default_factory=list)  # the GT boxes' category names


def _coco_file(d: Path) -> tuple[Path, Path]:
    """(the COCO json, the folder its file_names are relative to)."""
    ann = sorted((d / "annotations").glob("instances_*.json")) if (d / "annotations").is_dir() else []
    if len(ann) == 1:
        return ann[0], d / ann[0].stem.removeprefix("instances_")
    loose = sorted(d.glob("*.json"))
    if len(ann) > 1 or (not ann and len(loose) != 1):
        found = ", ".join(p.name for p in ann or loose) or "none"
        raise HwangmodError(f"--real-test needs exactly one COCO instances file (found: {found})", d)
    return loose[0], d / "images" if (d / "images").is_dir() else d


def load_photos(folder) -> list[Photo]:
    """The photos of a --real-test folder (see the module docstring), with their GT boxes."""
    d = Path(folder)
    if not d.is_dir():
        raise HwangmodError("--real-test folder not found", d)
    path, img_dir = _coco_file(d)
    try:
        doc = json.loads(path.read_text())
        cats = {int(c["id"]): str(c.get("name", c["id"])) for c in doc.get("categories", [])}
        anns: dict = {}
        for a in doc["annotations"]:
            anns.setdefault(int(a["image_id"]), []).append(a)
        photos = []
        for im in doc["images"]:
            W, H = int(im["width"]), int(im["height"])
            K = (np.asarray(im["cam_K"], float).reshape(3, 3) if "cam_K" in im else
                 intrinsics(D435_F_AT_640 * W / 640, D435_F_AT_640 * W / 640, (W - 1) / 2, (H - 1) / 2))
            a = anns.get(int(im["id"]), [])
            photos.append(Photo(int(im["id"]), img_dir / im["file_name"], W, H, K,
                                np.array([x["bbox"] for x in a], float).reshape(-1, 4),
                                np.array([bool(x.get("iscrowd", 0)) for x in a], bool),
                                [cats.get(int(x["category_id"]), str(x["category_id"])) for x in a]))
    except (ValueError, KeyError, TypeError) as exc:
        raise HwangmodError(f"not a COCO instances file ({type(exc).__name__}: {exc})", path) from None
    if not photos:
        raise HwangmodError("the COCO file lists no images", path)
    missing = [p.path for p in photos if not p.path.exists()]
    if missing:
        raise HwangmodError(f"{len(missing)} photo(s) of the COCO file are missing, the first", missing[0])
    return photos


def coco_xywh(box) -> list[float]:
    """hwangmod box [x1, y1, x2, y2] (pixel centres) -> COCO [x, y, w, h] (pixel edges)."""
    x1, y1, x2, y2 = (float(v) for v in box)
    return [x1, y1, x2 - x1 + 1.0, y2 - y1 + 1.0]


def match_counts(photo: Photo, dets) -> tuple[int, int, int]:
    """(matched detections, non-crowd GT boxes, detections not ignored) of one photo (module docstring)."""
    from pycocotools import mask as mask_util

    gt = photo.boxes
    need = ~photo.crowd
    ds = sorted(dets, key=lambda d: -d[1])
    if not ds or not len(gt):
        return 0, int(need.sum()), len(ds)
    ious = mask_util.iou([coco_xywh(d[2]) for d in ds], gt.tolist(), photo.crowd.astype(np.uint8).tolist())
    used, matched, ignored = set(), 0, 0
    for row in np.asarray(ious, float).reshape(len(ds), len(gt)):
        cand = [j for j in range(len(gt)) if need[j] and j not in used and row[j] >= MATCH_IOU]
        if cand:
            used.add(max(cand, key=lambda j: row[j]))
            matched += 1
        elif any(photo.crowd[j] and row[j] >= MATCH_IOU for j in range(len(gt))):
            ignored += 1
    return matched, int(need.sum()), len(ds) - ignored


def ap50(photos: list[Photo], dets: list) -> float | None:
    """Class-agnostic COCO AP at IoU 0.5 (pycocotools), 0..1; None without any non-crowd GT box."""
    import contextlib
    import io

    from pycocotools.coco import COCO
    from pycocotools.cocoeval import COCOeval

    images, anns = [], []
    for p in photos:
        images.append({"id": p.id, "width": p.width, "height": p.height})
        for b, c in zip(p.boxes, p.crowd):
            anns.append({"id": len(anns) + 1, "image_id": p.id, "category_id": 1, "bbox": [float(v) for v in b],
                         "area": float(b[2] * b[3]), "iscrowd": int(c)})
    if not any(not c for p in photos for c in p.crowd):
        return None
    res = [{"image_id": p.id, "category_id": 1, "bbox": coco_xywh(d[2]), "score": float(d[1])}
           for p, ds in zip(photos, dets) for d in ds]
    if not res:
        return 0.0
    with contextlib.redirect_stdout(io.StringIO()):  # pycocotools prints its progress
        gt = COCO()
        gt.dataset = {"images": images, "annotations": anns, "categories": [{"id": 1, "name": "fruit"}]}
        gt.createIndex()
        ev = COCOeval(gt, gt.loadRes(res), "bbox")
        ev.params.useCats = 0
        ev.params.iouThrs = np.array([MATCH_IOU])
        ev.evaluate()
        ev.accumulate()
    prec = ev.eval["precision"][0, :, 0, 0, -1]  # IoU 0.5, all recall points, the one class, area all, 100 dets
    prec = prec[prec > -1]
    return float(prec.mean()) if prec.size else 0.0


def evaluate_photos(photos: list[Photo], dets: list) -> dict:
    """``dets[i]``: photo i's [(obj_id, score, box)] -> {recall, precision, AP50, predicted_classes, ...}."""
    m = g = n = 0
    for p, ds in zip(photos, dets):
        a, b, c = match_counts(p, ds)
        m, g, n = m + a, g + b, n + c
    names = [class_name(int(d[0])) for ds in dets for d in ds]
    pred = {c: names.count(c) for c in dict.fromkeys(sorted(names))}
    gt_names = [c for p in photos for c, cr in zip(p.categories, p.crowd) if not cr]
    return {"photos": len(photos), "gt_boxes": g, "detections": n, "matched": m,
            "recall": m / g if g else None, "precision": m / n if n else None, "AP50": ap50(photos, dets),
            "predicted_classes": pred,
            "predicted_fractions": {c: v / len(names) for c, v in pred.items()} if names else {},
            "gt_categories": {c: gt_names.count(c) for c in dict.fromkeys(sorted(gt_names))},
            "population": f"class-agnostic, IoU >= {MATCH_IOU}; GT: the non-crowd COCO boxes; detections: every one "
                          "the predictor kept (its score threshold); AP50 by pycocotools (useCats 0)"}


def contact_sheet(photos: list[Photo], dets: list, out, cols: int = 4, tile_w: int = 240, limit: int = 16) -> Path:
    """A PNG grid of up to ``limit`` photos: GT boxes white, detections orange (ripe) / green (other class)
    with their scores; a title strip says what the colours mean."""
    import cv2

    from hwangmod.bop import images as bop_images

    tiles = []
    for p, ds in list(zip(photos, dets))[:limit]:
        im = bop_images.load_rgb(p.path).copy()
        s = tile_w / im.shape[1]
        im = cv2.resize(im, (tile_w, max(1, int(round(im.shape[0] * s)))), interpolation=cv2.INTER_AREA)
        for b in p.boxes:
            x, y, w, h = (b * s).tolist()
            cv2.rectangle(im, (int(x), int(y)), (int(x + w - 1), int(y + h - 1)), (255, 255, 255), 1)
        for o, score, box in ds:
            x1, y1, x2, y2 = (np.asarray(box, float) * s).tolist()
            col = (255, 140, 0) if class_name(int(o)) == "ripe" else (60, 200, 60)
            cv2.rectangle(im, (int(x1), int(y1)), (int(x2), int(y2)), col, 1)
            cv2.putText(im, f"{score:.2f}", (int(x1), max(8, int(y1) - 2)), cv2.FONT_HERSHEY_SIMPLEX, 0.3, col, 1)
        tiles.append(im)
    th = max(t.shape[0] for t in tiles)
    tiles = [np.pad(t, ((0, th - t.shape[0]), (0, 0), (0, 0))) for t in tiles]
    while len(tiles) % cols:
        tiles.append(np.zeros_like(tiles[0]))
    grid = np.vstack([np.hstack(tiles[i:i + cols]) for i in range(0, len(tiles), cols)])
    strip = np.full((18, grid.shape[1], 3), 32, np.uint8)
    cv2.putText(strip, f"{min(len(photos), limit)} of {len(photos)} photos: GT white, detections orange = ripe, "
                "green = unripe", (4, 13), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(out), cv2.cvtColor(np.vstack([strip, grid]), cv2.COLOR_RGB2BGR))
    return out
