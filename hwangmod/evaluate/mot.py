"""CLEAR MOT (Bernardin & Stiefelhagen 2008) and IDF1 (Ristani et al. 2016), as py-motmetrics computes them.

Per frame, GT objects and hypotheses are compared by the IoU distance d = 1 − IoU (pairs with IoU < 0.5
cannot match). Correspondences of earlier frames are kept while still possible; the rest are assigned by
the Hungarian method on d. An object matched to a different hypothesis than at its last match is an ID
switch; unmatched objects are misses (FN), unmatched hypotheses false positives (FP).

* MOTA = 1 − (FN + FP + IDSW) / GT;  MOTP = mean d over matches (motmetrics' convention: lower is better);
* fragmentations: per object, transitions tracked -> missed between its first and last tracked frame;
* IDF1 = 2 IDTP / (GT + hypotheses), IDTP from the one-to-one GT-track / hypothesis-track assignment
  that maximises the frames they match (IoU >= 0.5).

Input per sequence: ``{frame: (gt_ids, gt_boxes (N,4) [x1,y1,x2,y2], hyp_ids, hyp_boxes (M,4))}``.

Also the tracking files both sides share (``hwangmod track`` writes them, ``hwangmod eval tracking`` reads
them), so that evaluation never imports the tracker:

* MOT Challenge text files ``frame,id,x,y,w,h,score,-1,-1,-1`` (frame = im_id + 1, px; :func:`write_mot`,
  :func:`read_mot`, one per scene at :func:`mot_path`) and their per-frame hypotheses
  (:func:`hypotheses_from_mot`);
* the tracking ground truth of a split (:func:`gt_tracks`: track id = gt_id + 1, the projected GT model box
  of every fruit with visib_fract >= 0.1), and :func:`evaluate_tracking`, which puts both together.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.optimize import linear_sum_assignment

from hwangmod.bop.dataset import scene_track_ids, track_id
from hwangmod.bop.layout import DatasetLayout
from hwangmod.bop.targets import TARGET_MIN_VISIB
from hwangmod.core.boxes import iou_matrix, projected_box
from hwangmod.core.errors import FormatError

MAX_D = 0.5  # 1 − IoU


def _dist(gb, hb) -> np.ndarray:
    if len(gb) == 0 or len(hb) == 0:
        return np.zeros((len(gb), len(hb)))
    d = 1.0 - iou_matrix(np.asarray(gb, float), np.asarray(hb, float))
    d[d > MAX_D] = np.nan
    return d


def clear_mot(frames: dict) -> dict:
    last: dict = {}  # object -> hypothesis of its last match
    n_gt = n_hyp = fn = fp = sw = 0
    dsum, n_match = 0.0, 0
    states: dict = {}  # object -> list of "T"/"M" (tracked / missed) in frame order
    idtp_pairs: dict = {}
    for f in sorted(frames):
        gids, gb, hids, hb = frames[f]
        gids, hids = list(gids), list(hids)
        n_gt += len(gids)
        n_hyp += len(hids)
        D = _dist(gb, hb)
        valid = ~np.isnan(D)
        for i, j in zip(*np.nonzero(valid)):
            idtp_pairs[(gids[i], hids[j])] = idtp_pairs.get((gids[i], hids[j]), 0) + 1
        matched_g, matched_h, pairs = set(), set(), []
        for i, o in enumerate(gids):  # keep earlier correspondences
            h = last.get(o)
            if h is not None and h in hids:
                j = hids.index(h)
                if valid[i, j] and j not in matched_h:
                    matched_g.add(i)
                    matched_h.add(j)
                    pairs.append((i, j, False))
        rest_g = [i for i in range(len(gids)) if i not in matched_g]
        rest_h = [j for j in range(len(hids)) if j not in matched_h]
        if rest_g and rest_h:
            sub = D[np.ix_(rest_g, rest_h)]
            if (~np.isnan(sub)).any():
                cost = np.where(np.isnan(sub), 1e6, sub)
                for a, b in zip(*linear_sum_assignment(cost)):
                    if not np.isnan(sub[a, b]):
                        i, j = rest_g[a], rest_h[b]
                        o = gids[i]
                        pairs.append((i, j, o in last and last[o] != hids[j]))
                        matched_g.add(i)
                        matched_h.add(j)
        for i, j, is_switch in pairs:
            sw += is_switch
            dsum += D[i, j]
            n_match += 1
            last[gids[i]] = hids[j]
            states.setdefault(gids[i], []).append("T")
        for i, o in enumerate(gids):
            if i not in matched_g:
                fn += 1
                states.setdefault(o, []).append("M")
        fp += len(hids) - len(matched_h)
    frag = 0
    for seq in states.values():
        tracked = [k for k, s in enumerate(seq) if s == "T"]
        if tracked:
            span = seq[tracked[0]:tracked[-1] + 1]
            frag += sum(1 for a, b in zip(span, span[1:]) if a == "T" and b == "M")
    g_ids = sorted({o for (o, _) in idtp_pairs} | set(states))
    h_ids = sorted({h for (_, h) in idtp_pairs})
    idtp = 0
    if g_ids and h_ids:
        W = np.zeros((len(g_ids), len(h_ids)))
        gi, hi = {o: k for k, o in enumerate(g_ids)}, {h: k for k, h in enumerate(h_ids)}
        for (o, h), c in idtp_pairs.items():
            W[gi[o], hi[h]] = c
        r, c = linear_sum_assignment(-W)
        idtp = int(W[r, c].sum())
    return {
        "num_objects": n_gt, "num_predictions": n_hyp, "num_matches": n_match, "num_misses": fn,
        "num_false_positives": fp, "num_switches": sw, "num_fragmentations": frag,
        "mota": 1.0 - (fn + fp + sw) / n_gt if n_gt else float("nan"),
        "motp": dsum / n_match if n_match else float("nan"),
        "idtp": idtp, "idfp": n_hyp - idtp, "idfn": n_gt - idtp,
        "idf1": 2 * idtp / (n_gt + n_hyp) if n_gt + n_hyp else float("nan"),
        "idp": idtp / n_hyp if n_hyp else float("nan"), "idr": idtp / n_gt if n_gt else float("nan"),
    }


def combine(per_seq: dict) -> dict:
    """Overall metrics from per-sequence results (sums of counts, recomputed ratios)."""
    keys = ("num_objects", "num_predictions", "num_matches", "num_misses", "num_false_positives", "num_switches",
            "num_fragmentations", "idtp", "idfp", "idfn")
    tot = {k: sum(r[k] for r in per_seq.values()) for k in keys}
    msum = sum(r["motp"] * r["num_matches"] for r in per_seq.values() if r["num_matches"])
    n, h = tot["num_objects"], tot["num_predictions"]
    tot.update(mota=1.0 - (tot["num_misses"] + tot["num_false_positives"] + tot["num_switches"]) / n if n else float("nan"),
               motp=msum / tot["num_matches"] if tot["num_matches"] else float("nan"),
               idf1=2 * tot["idtp"] / (n + h) if n + h else float("nan"))
    return tot


# ---------------------------------------------------------------- tracking files and ground truth


def mot_path(out_dir, split: str, scene_id: int) -> Path:
    """The MOT file of one scene under a ``hwangmod track --out`` folder."""
    return Path(out_dir) / split / f"{scene_id:06d}.txt"


def write_mot(path, rows) -> None:
    """rows [(frame, id, x, y, w, h, score)] -> a MOT Challenge text file (px with 2 decimals)."""
    Path(path).write_text("".join(f"{f},{i},{x:.2f},{y:.2f},{w:.2f},{h:.2f},{s:.4f},-1,-1,-1\n"
                                  for f, i, x, y, w, h, s in rows))


def read_mot(path) -> list[tuple]:
    """MOT file -> [(frame, id, x, y, w, h, score)]; a malformed line is a FormatError with its number."""
    path = Path(path)
    if not path.exists():
        raise FormatError("file not found", path)
    rows = []
    for n, line in enumerate(path.read_text().splitlines(), start=1):
        if not line.strip():
            continue
        f = line.split(",")
        try:
            rows.append((int(float(f[0])), int(float(f[1])), *(float(x) for x in f[2:7])))
        except (ValueError, IndexError):
            raise FormatError(f"line {n}: expected frame,id,x,y,w,h,score,...", path) from None
    return rows


def hypotheses_from_mot(rows) -> dict[int, tuple[list[int], np.ndarray]]:
    """Parsed MOT rows -> {im_id: (track ids, boxes (M,4) [x1, y1, x2, y2] px)}, im_id = frame − 1,
    rows of a frame in file order."""
    by_im: dict = {}
    for f, i, x, y, w, h, *_ in rows:
        by_im.setdefault(int(f) - 1, []).append((int(i), [x, y, x + w, y + h]))
    return {im: ([i for i, _ in v], np.array([b for _, b in v], float).reshape(-1, 4)) for im, v in by_im.items()}


def gt_tracks(gt) -> dict[int, dict[int, list]]:
    """{scene: {im_id: [(track_id, box [x1,y1,x2,y2], obj_id, t), ...]}} of the fruit with visib_fract
    >= 0.1 of a :class:`~hwangmod.evaluate.data.SplitGT`; track_id from the scene's tracks file
    (:func:`hwangmod.bop.dataset.scene_track_ids`), box the projected model box
    (:func:`hwangmod.core.boxes.projected_box`), t = cam_t_m2c (mm)."""
    out: dict = {}
    dl, ids = DatasetLayout(gt.root), {}
    for (sid, im), img in sorted(gt.images.items()):
        if sid not in ids:
            ids[sid] = scene_track_ids(dl.scene(gt.split, sid))
        rows = []
        for g_id, (g, inf) in enumerate(zip(img["gts"], img["infos"])):
            if inf["visib_fract"] >= TARGET_MIN_VISIB:
                box = projected_box(img["K"], g["cam_R_m2c"], g["cam_t_m2c"], gt.models[g["obj_id"]].pts)
                if box is not None:  # a visible fruit is in front of the camera: always true
                    rows.append((ids[sid].get(g_id, track_id(g_id)), box, g["obj_id"], g["cam_t_m2c"]))
        out.setdefault(sid, {})[im] = rows
    return out


def sequence_frames(truth: dict, hyp: dict) -> dict:
    """One scene's ground truth ``{im_id: [(track_id, box, ...)]}`` (a :func:`gt_tracks` value) and
    hypotheses (:func:`hypotheses_from_mot`) -> the per-frame input of :func:`clear_mot` over the GT frames."""
    none = ([], np.zeros((0, 4)))
    return {im: ([r[0] for r in rows], np.array([r[1] for r in rows], float).reshape(-1, 4), *hyp.get(im, none))
            for im, rows in truth.items()}


def evaluate_tracking(gt, tracks_dir) -> dict[int, dict]:
    """{scene: :func:`clear_mot` metrics} of the MOT files under ``tracks_dir`` (a ``hwangmod track --out``
    folder) against the tracking ground truth of ``gt`` (a SplitGT); :func:`combine` gives the total."""
    return {sid: clear_mot(sequence_frames(truth, hypotheses_from_mot(read_mot(mot_path(tracks_dir, gt.split, sid)))))
            for sid, truth in sorted(gt_tracks(gt).items())}
