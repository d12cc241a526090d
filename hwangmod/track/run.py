"""``hwangmod track``: SORT + harvest logic over every sequence of a split; MOT files; drawing.

Detections per frame come from a BOP19 results CSV (box = the estimate's projected model box) or from the
ground truth (``--from-gt``: visible fruit, visib_fract >= 0.1, projected GT boxes with Gaussian pixel noise
and random drops, seeded). Frames are a scene's images in im_id order (the scene_tracks ``frames`` when
present). Output under OUT/<split>/:

* ``<scene:06d>.txt`` — MOT Challenge format ``frame,id,x,y,w,h,score,-1,-1,-1`` (frame = im_id + 1, px);
* ``<scene:06d>_modes.json`` — per frame: mode (no fruit / green class / harvest / navigation), the harvest
  order as track ids (harvest mode), the nearest ripe distance (mm) and each track's class and t (mm).

The MOT format and the tracking ground truth (track id = gt_id + 1, projected GT boxes of visible fruit)
live in :mod:`hwangmod.evaluate.mot`, which ``hwangmod eval tracking`` shares; track imports evaluate,
never the other way round.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from hwangmod.bop import layout
from hwangmod.bop.dataset import load_scene_tracks
from hwangmod.core.boxes import projected_box
from hwangmod.core.classes import HARVEST_RANGE_MM
from hwangmod.core.errors import HwangmodError
from hwangmod.evaluate.data import SplitGT
from hwangmod.evaluate.mot import gt_tracks, mot_path, read_mot, write_mot  # noqa: F401  (read_mot: API)
from hwangmod.track.harvest import HarvestPlanner
from hwangmod.track.sort import Sort


def scene_frames(gt: SplitGT) -> dict[int, list[int]]:
    """{scene_id: im_ids in time order} (the scene_tracks ``frames`` of a sequence, else im_id order)."""
    out: dict = {}
    for sid, im in sorted(gt.images):
        out.setdefault(sid, []).append(im)
    dl = layout.DatasetLayout(gt.root)
    for sid in out:
        tracks = load_scene_tracks(dl.scene(gt.split, sid))
        if tracks is not None:
            out[sid] = tracks["frames"]
    return out


def mode_counts(results: dict) -> dict[str, int]:
    """{mode: frames in that mode} over every sequence of :func:`track_split`'s result."""
    counts: dict = {}
    for r in results.values():
        for m in r["modes"]:
            counts[m["mode"]] = counts.get(m["mode"], 0) + 1
    return counts


def detections_from_gt(gt: SplitGT, noise_px: float = 0.0, drop: float = 0.0, seed: int = 0) -> dict:
    """{(scene, im): (boxes (N,4), scores, classes, t)} from the visible GT fruit, perturbed."""
    rng = np.random.default_rng(seed)
    out = {}
    for sid, frames in gt_tracks(gt).items():
        for im, rows in frames.items():
            keep = [r for r in rows if rng.random() >= drop]
            boxes = np.array([r[1] for r in keep], float).reshape(-1, 4)
            if noise_px > 0 and len(boxes):
                boxes = boxes + rng.normal(0, noise_px, boxes.shape)
                boxes[:, 2:] = np.maximum(boxes[:, 2:], boxes[:, :2] + 1.0)
            out[(sid, im)] = (boxes, np.ones(len(keep)), np.array([r[2] for r in keep], int),
                              np.array([r[3] for r in keep], float).reshape(-1, 3))
    return out


def detections_from_results(results, gt: SplitGT, min_score: float = 0.0) -> dict:
    out: dict = {}
    for r in results:
        key = (r["scene_id"], r["im_id"])
        if r["score"] < min_score or key not in gt.images or r["obj_id"] not in gt.models:
            continue
        box = projected_box(gt.images[key]["K"], r["R"], r["t"], gt.models[r["obj_id"]].pts)
        if box is not None:  # an estimate behind the camera is no detection
            out.setdefault(key, []).append((box, r["score"], r["obj_id"], r["t"]))
    return {k: (np.array([v[0] for v in vs]), np.array([v[1] for v in vs]), np.array([v[2] for v in vs], int),
                np.array([v[3] for v in vs], float)) for k, vs in out.items()}


def track_split(gt: SplitGT, dets: dict, out_dir, max_age: int = 1, min_hits: int = 3, iou: float = 0.3,
                threshold_mm: float = HARVEST_RANGE_MM, hysteresis_mm: float = 0.0) -> dict:
    """Run SORT and the harvest planner over every scene; write MOT and mode files; return per-scene rows."""
    out = Path(out_dir) / gt.split
    out.mkdir(parents=True, exist_ok=True)
    empty = (np.zeros((0, 4)), np.zeros(0), np.zeros(0, int), np.zeros((0, 3)))
    results = {}
    for sid, frames in scene_frames(gt).items():
        sort = Sort(max_age=max_age, min_hits=min_hits, iou_threshold=iou)
        planner = HarvestPlanner(threshold_mm, hysteresis_mm, ripe_ids=gt.class_map.obj_ids_of("ripe"))
        mot, modes = [], []
        for im in frames:
            boxes, scores, classes, t = dets.get((sid, im), empty)
            tr = sort.update(boxes, scores, classes, t)
            plan = planner.step(tr.classes, tr.t)
            for b, i, s in zip(tr.boxes, tr.ids, tr.scores):
                mot.append((im + 1, int(i), float(b[0]), float(b[1]), float(b[2] - b[0]), float(b[3] - b[1]), float(s)))
            modes.append({"im_id": im, "mode": plan.mode, "harvest_order": [int(tr.ids[k]) for k in plan.order],
                          "nearest_ripe_mm": plan.nearest_ripe_mm,
                          "tracks": {str(int(i)): {"obj_id": int(c), "t_mm": [round(float(x), 2) for x in tt]}
                                     for i, c, tt in zip(tr.ids, tr.classes, tr.t)}})
        write_mot(mot_path(out_dir, gt.split, sid), mot)
        (out / f"{sid:06d}_modes.json").write_text(json.dumps(modes, indent=1))
        results[sid] = {"mot": mot, "modes": modes}
    return results


def draw_frames(gt: SplitGT, tracked: dict, out_dir, gif: bool = True, max_frames: int | None = None) -> list[Path]:
    """Boxes, track ids, harvest numbers and a mode banner on each frame's RGB (PNG per frame + GIF)."""
    import cv2

    from hwangmod.bop.images import load_rgb

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    colours = {"ripe": (230, 120, 20), "unripe": (60, 170, 40)}
    banner = {"harvest": (200, 40, 40), "navigation": (40, 90, 200), "green class": (60, 140, 60), "no fruit": (90, 90, 90)}
    for sid, res in tracked.items():
        sl = layout.DatasetLayout(gt.root).scene(gt.split, sid)
        frames = []
        by_frame: dict = {}
        for f, i, x, y, w, h, _s in res["mot"]:
            by_frame.setdefault(f - 1, []).append((i, x, y, w, h))
        for m in res["modes"][:max_frames]:
            im = load_rgb(sl.find_rgb(m["im_id"])).copy()
            scale = max(1, 480 // im.shape[0])
            if scale > 1:
                im = cv2.resize(im, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
            order = {tid: k + 1 for k, tid in enumerate(m["harvest_order"])}
            for i, x, y, w, h in by_frame.get(m["im_id"], []):
                c = colours.get(gt.class_map.name(m["tracks"].get(str(i), {}).get("obj_id", 0)), (255, 255, 255))
                p0, p1 = (int(x * scale), int(y * scale)), (int((x + w) * scale), int((y + h) * scale))
                cv2.rectangle(im, p0, p1, c, 2)
                label = f"#{order[i]}" if i in order else f"id {i}"
                (tw, th), _ = cv2.getTextSize(label, cv2.FONT_HERSHEY_SIMPLEX, 0.45, 1)
                cv2.putText(im, label, label_origin(p0, p1, tw, th, im.shape[1], im.shape[0]), cv2.FONT_HERSHEY_SIMPLEX,
                            0.45, c, 1, cv2.LINE_AA)
            cv2.rectangle(im, (0, 0), (im.shape[1], BANNER_PX), banner.get(m["mode"], (0, 0, 0)), -1)
            near = "" if m["nearest_ripe_mm"] is None else f"  nearest ripe {m['nearest_ripe_mm']:.0f} mm"
            cv2.putText(im, f"{m['mode'].upper()}{near}", (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1,
                        cv2.LINE_AA)
            p = out / f"{sid:06d}_{m['im_id']:06d}.png"
            cv2.imwrite(str(p), im[..., ::-1])
            written.append(p)
            frames.append(im)
        if gif and frames:
            import imageio.v3 as iio

            p = out / f"{sid:06d}.gif"
            iio.imwrite(p, np.stack(frames), duration=200, loop=0)
            written.append(p)
    if not written:
        raise HwangmodError("nothing to draw (no frames)", out)
    return written


BANNER_PX = 22  # the mode banner across the top of a rendered tracking frame


def label_origin(p0, p1, tw: int, th: int, W: int, H: int) -> tuple[int, int]:
    """Where a box's id label (``tw`` x ``th`` px) starts so it lies wholly inside the W x H frame and below
    the banner: above the box where there is room, else just inside its top edge; shifted left at the right border."""
    x = min(max(int(p0[0]), 0), max(W - tw - 1, 0))
    y = int(p0[1]) - 4
    if y - th < BANNER_PX:
        y = max(int(p0[1]), BANNER_PX) + th + 3
    return x, min(y, H - 3)
