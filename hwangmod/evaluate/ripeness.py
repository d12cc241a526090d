"""``hwangmod eval ripeness``: is each fruit found, and is its ripeness right?

Detections (rows of a BOP19 results CSV, class = the obj_id's class in the dataset's classes.json, so
a detection of any size model of the right class is correct) and GT fruit (instances with visib_fract >= 0.1,
the targets rule; less visible ones are ignored, as in BOP24) are compared by the 2D IoU of their
projected model boxes (:func:`hwangmod.core.boxes.projected_box`, the box training targets and tracking use too;
a pose with no model point in front of the camera has no box and matches nothing). Per image, detections
in decreasing score are matched greedily to the unmatched GT of highest IoU >= ``iou``, whatever the
class; then the matched pairs give the ripe/unripe confusion matrix, unmatched GT are *missed* and
unmatched detections *spurious*.
Recall_c = correct_c / GT_c; precision_c = correct_c / detections labelled c; accuracy = correct / matched
(the paper's recognition rate), per class and per scene.
"""

from __future__ import annotations

import numpy as np

from hwangmod.bop.targets import TARGET_MIN_VISIB
from hwangmod.core.boxes import iou_matrix, projected_box
from hwangmod.evaluate.data import SplitGT

MIN_VISIB = TARGET_MIN_VISIB  # GT fruit less visible than this are ignored (the targets rule)
NO_BOX = np.full(4, np.nan)  # the box of a pose with no model point in front of the camera: IoU 0 with all


def _box(K, R, t, pts) -> np.ndarray:
    b = projected_box(K, R, t, pts)
    return NO_BOX if b is None else b


def evaluate_ripeness(results, gt: SplitGT, iou: float = 0.5, min_score: float = 0.0,
                      min_visib: float = MIN_VISIB) -> dict:
    """The confusion, recall, precision and accuracy above; GT fruit less visible than ``min_visib`` are
    ignored. Also ``all_correct_rate`` = correct / every GT fruit counted (found *and* right, over all) and
    ``detection_precision`` = matched / (matched + spurious)."""
    cm = gt.class_map
    obj_ids = sorted(gt.models)
    names = list(dict.fromkeys(cm.name(o) for o in obj_ids))  # classes, in obj_id order (ripe, unripe)
    idx = {o: names.index(cm.name(o)) for o in obj_ids}  # obj_id -> its class's row/column
    n = len(names)
    conf = np.zeros((n + 1, n + 1), int)  # rows GT class (+ spurious), cols predicted (+ missed)
    per_scene: dict = {}
    dets: dict = {}
    for r in results:
        if r["score"] >= min_score and r["obj_id"] in idx:
            dets.setdefault((r["scene_id"], r["im_id"]), []).append(r)
    for key, img in sorted(gt.images.items()):
        K = img["K"]
        # every GT fruit can take a detection; those below MIN_VISIB are "ignored": a detection matched to
        # one is neither correct nor spurious, and missing them costs nothing
        gts = [(g["obj_id"], _box(K, g["cam_R_m2c"], g["cam_t_m2c"], gt.models[g["obj_id"]].pts),
                inf["visib_fract"] >= min_visib) for g, inf in zip(img["gts"], img["infos"]) if g["obj_id"] in idx]
        ds = sorted(dets.get(key, []), key=lambda r: -r["score"])
        used = set()
        sc = per_scene.setdefault(key[0], {"fruit": 0, "found": 0, "correct": 0})
        sc["fruit"] += sum(e for _, _, e in gts)
        ious = iou_matrix([_box(K, d["R"], d["t"], gt.models[d["obj_id"]].pts) for d in ds], [gb for _, gb, _ in gts])
        for d, row in zip(ds, ious):
            best, best_key = None, None
            for j, (_, _, eligible) in enumerate(gts):
                if j not in used:
                    v = row[j]
                    if v >= iou and (best_key is None or (eligible, v) > best_key):
                        best, best_key = j, (eligible, v)
            if best is None:
                conf[n, idx[d["obj_id"]]] += 1
                continue
            used.add(best)
            if not gts[best][2]:
                continue
            conf[idx[gts[best][0]], idx[d["obj_id"]]] += 1
            sc["found"] += 1
            sc["correct"] += idx[gts[best][0]] == idx[d["obj_id"]]
        for j, (o, _, eligible) in enumerate(gts):
            if j not in used and eligible:
                conf[idx[o], n] += 1
    cls = {}
    for i, name in enumerate(names):
        n_gt = int(conf[i].sum())
        n_pred = int(conf[:, i].sum())
        cls[name] = {"gt": n_gt, "detected_as": n_pred, "correct": int(conf[i, i]),
                              "recall": conf[i, i] / n_gt if n_gt else None,
                              "precision": conf[i, i] / n_pred if n_pred else None,
                              "missed": int(conf[i, n])}
    matched = int(conf[:n, :n].sum())
    correct = int(np.trace(conf[:n, :n]))
    for s in per_scene.values():
        s["rate"] = s["correct"] / s["fruit"] if s["fruit"] else None
    return {"classes": cls, "confusion": {"rows_gt": names + ["spurious"], "cols_pred": names + ["missed"],
                                          "matrix": conf.tolist()},
            "matched": matched, "correct": correct, "accuracy": correct / matched if matched else None,
            "detection_recall": matched / int(conf[:n].sum()) if conf[:n].sum() else None,
            "detection_precision": matched / (matched + int(conf[n, :n].sum())) if matched + conf[n, :n].sum() else None,
            "all_correct_rate": correct / int(conf[:n].sum()) if conf[:n].sum() else None,
            "gt_fruit": int(conf[:n].sum()), "spurious": int(conf[n, :n].sum()), "per_scene": per_scene, "iou": iou,
            "min_visib": min_visib}


def format_report(rep: dict) -> str:
    c = rep["confusion"]
    w = max(len(x) for x in c["rows_gt"] + c["cols_pred"]) + 2
    lines = ["GT \\ predicted".ljust(w + 4) + "".join(x.rjust(w) for x in c["cols_pred"])]
    for name, row in zip(c["rows_gt"], c["matrix"]):
        lines.append(name.ljust(w + 4) + "".join(str(v).rjust(w) for v in row))
    for name, v in rep["classes"].items():
        r = "-" if v["recall"] is None else f"{100 * v['recall']:.1f}%"
        p = "-" if v["precision"] is None else f"{100 * v['precision']:.1f}%"
        lines.append(f"{name}: recall {r}, precision {p}")
    acc = "-" if rep["accuracy"] is None else f"{100 * rep['accuracy']:.2f}%"
    lines.append(f"ripeness accuracy {acc} on {rep['matched']} matched fruit; {rep['spurious']} spurious")
    lines.append("scene  fruit  found  correct  rate")
    for sid, s in sorted(rep["per_scene"].items()):
        rate = "-" if s["rate"] is None else f"{100 * s['rate']:.1f}%"
        lines.append(f"{sid:<6} {s['fruit']:<6} {s['found']:<6} {s['correct']:<8} {rate}")
    return "\n".join(lines)
