"""``hwangmod eval poses``: per-instance errors, the paper's accuracy table and BOP19 average recall.

BOP19, rule for rule as the toolkit's ``eval_bop19_pose.py`` (``eval_calc_errors`` + ``eval_calc_scores``
with ``visib_gt_min = -1``): for each target (image, object, inst_count) the inst_count highest-scoring
estimates (ties in file order); errors against the valid GTs of that object in the image (the toolkit
computes them against every GT, but its matching gives only a valid GT an estimate: the same result); skips as
``eval_calc_errors``: MSSD = inf when the 3D bounding spheres do not overlap (centre distance >= diameter),
VSD = 1 when their *projections* do not overlap (:func:`~hwangmod.evaluate.pose_error.overlapping_sphere_projections`),
MSPD never skipped by the toolkit (here a pair whose exact lower bound is above the largest
threshold is set to inf uncomputed: the same matches, see :func:`mspd_bounded`). Valid GTs are the inst_count most visible GTs of the object (``scene_gt_valid``);
per threshold, ``pose_matching.match_poses``: greedy in decreasing score, each estimate to the unmatched
*valid* GT with the lowest error below the threshold (strict <) -- an invalid GT never takes an estimate;
recall = matched valid GTs / valid GTs. AR_VSD averages 10 taus x 10 thresholds, AR_MSSD and AR_MSPD 10
thresholds each; AR = their mean. Time: the mean over images of the per-image time, or -1 when any row's
time is negative (``inout.check_consistent_timings``), as the toolkit reports it.

Paper accuracies (ADD, ADD-S, ADD(-S) at 10 % of the diameter; 5 cm / 5 deg; 2D projection 5 px): each
valid GT of a target is paired with at most one of the target's estimates (Hungarian on centre distance);
an unpaired GT counts as wrong.

What a gripper needs, beside them (:func:`stem_and_translation`): ``stem_axis_err_deg`` -- the angle between
the estimate's stem axis R̂·ẑ and the GT's R·ẑ (:mod:`hwangmod.bop.stem`; model +Z is the stem, so a
rotation about it costs nothing and a tilt costs its angle) -- and ``t_err_mm`` = ‖t̂ − t‖, each as median
and 90th percentile over the paired GT instances and as the percentage of *all* valid GT instances
within 15 deg / within 10 % of the diameter (an unpaired GT counts as outside). Every figure states its
population: ``instances`` (the valid GTs of the BOP19 targets, visib_fract >= 0.1) and ``matched``.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

from hwangmod.bop import stem
from hwangmod.core.classes import class_name
from hwangmod.evaluate import pose_error as pe
from hwangmod.evaluate.data import SplitGT, group_results, load_split

VSD_TAUS = tuple(np.round(np.arange(0.05, 0.51, 0.05), 2))
VSD_THRESHOLDS = tuple(np.round(np.arange(0.05, 0.51, 0.05), 2))
MSSD_THRESHOLDS = tuple(np.round(np.arange(0.05, 0.51, 0.05), 2))  # x diameter
MSPD_THRESHOLDS = tuple(range(5, 51, 5))  # px at 640 px width
VSD_DELTA = 15.0
ADD_FRACTION = 0.1
STEM_WITHIN_DEG = 15.0


def _valid_gts(img, obj, inst_count):
    ids = [k for k, g in enumerate(img["gts"]) if g["obj_id"] == obj]
    ids.sort(key=lambda k: -img["infos"][k]["visib_fract"])
    return ids, set(ids[:inst_count])


def _match_count(errors, valid, threshold) -> int:
    """The toolkit's ``match_poses`` (estimates already in decreasing score): each estimate takes the
    unmatched valid GT of lowest error < threshold; GTs outside ``valid`` are never candidates.
    Returns the number of matched (valid) GTs."""
    used, n = set(), 0
    for row in errors:
        best, best_e = None, threshold
        for gid, e in row.items():
            if gid in valid and gid not in used and e < best_e:
                best, best_e = gid, e
        if best is not None:
            used.add(best)
            n += 1
    return n


def evaluate_poses(results, gt: SplitGT, vsd: bool = True) -> dict:
    """The report (see the module docstring); VSD is skipped, with a note, when the split has no depth/."""
    notes = list(gt.notes)
    if vsd and not gt.has_depth:
        vsd = False
        notes.append("VSD skipped: the split has no depth images (AR is not reported; AR_MSSD and AR_MSPD are)")
    by_key = group_results(results)
    syms = {o: pe.symmetry_transforms(m.info) for o, m in gt.models.items()}
    sps = {o: pe.sym_points(m.pts, syms[o]) for o, m in gt.models.items()}
    scale_px = 640.0 / gt.width
    # MSPD is computed for every (estimate, GT) pair, as the toolkit does; a pair whose error is surely above
    # the largest threshold cannot be matched, so it is set to inf without computing it: every point of the
    # estimate projects into its model box's image and every symmetric GT point into its own, so the gap
    # between the two image boxes is a lower bound of MSPD (exact; :func:`mspd_bounded`).
    boxes = {o: (pe.corners([m.pts.min(axis=0), m.pts.max(axis=0)]),
                 pe.corners([sps[o].reshape(-1, 3).min(axis=0), sps[o].reshape(-1, 3).max(axis=0)]))
             for o, m in gt.models.items()}
    n_valid = 0
    rec_mssd = np.zeros(len(MSSD_THRESHOLDS))
    rec_mspd = np.zeros(len(MSPD_THRESHOLDS))
    rec_vsd = np.zeros((len(VSD_TAUS), len(VSD_THRESHOLDS)))
    per_instance = []
    for tgt in gt.targets:
        key = (tgt["scene_id"], tgt["im_id"])
        img = gt.images.get(key)
        if img is None:
            continue
        obj, k = tgt["obj_id"], tgt["inst_count"]
        m = gt.models[obj]
        ests = by_key.get((key[0], key[1], obj), [])[:k]
        ids, valid = _valid_gts(img, obj, k)
        n_valid += len(valid)
        K = img["K"]
        e_mssd, e_mspd, e_vsd = [], [], []
        depth = gt.depth(*key) if (vsd and ests) else None
        cands = [gid for gid in ids if gid in valid]  # _match_count never gives an invalid GT an estimate
        for est in ests:
            rm, rp, rv = {}, {}, {}
            for gid in cands:
                g = img["gts"][gid]
                overlap = np.linalg.norm(est["t"] - g["cam_t_m2c"]) < m.diameter
                rm[gid] = (pe.mssd(est["R"], est["t"], g["cam_R_m2c"], g["cam_t_m2c"], m.pts, syms[obj], sps[obj])
                           if overlap else np.inf)
                rp[gid] = mspd_bounded(est, g, K, m, syms[obj], sps[obj], boxes[obj], scale_px)
                if depth is not None:
                    rv[gid] = vsd_pair(est, g, depth, K, m)
            e_mssd.append({g: v / m.diameter for g, v in rm.items()})
            e_mspd.append(rp)
            e_vsd.append(rv)
        for i, th in enumerate(MSSD_THRESHOLDS):
            rec_mssd[i] += _match_count(e_mssd, valid, th)
        for i, th in enumerate(MSPD_THRESHOLDS):
            rec_mspd[i] += _match_count(e_mspd, valid, th)
        if vsd:
            for a in range(len(VSD_TAUS)):
                rows = [{g: v[a] for g, v in r.items()} for r in e_vsd]
                for b, th in enumerate(VSD_THRESHOLDS):
                    rec_vsd[a, b] += _match_count(rows, valid, th)
        per_instance += _paper_errors(tgt, img, ests, sorted(valid), m, K)
    rec_mssd, rec_mspd, rec_vsd = (x / max(n_valid, 1) for x in (rec_mssd, rec_mspd, rec_vsd))
    ar = {"AR_MSSD": float(rec_mssd.mean()), "AR_MSPD": float(rec_mspd.mean())}
    if vsd:
        ar["AR_VSD"] = float(rec_vsd.mean())
        ar["AR"] = float(np.mean([ar["AR_VSD"], ar["AR_MSSD"], ar["AR_MSPD"]]))
    return {"targets": len(gt.targets), "valid_gts": n_valid, "estimates": len(results), "bop19": ar,
            "recall_mssd": dict(zip(map(float, MSSD_THRESHOLDS), rec_mssd.tolist())),
            "recall_mspd": dict(zip(map(float, MSPD_THRESHOLDS), rec_mspd.tolist())),
            "accuracy": accuracy_table(per_instance, gt.class_map), **stem_and_translation(per_instance),
            "instances": per_instance, "times": _times(results),
            "notes": notes, "class_names": {int(o): gt.class_map.name(o) for o in sorted(gt.models)}}


def _paper_errors(tgt, img, ests, valid, m, K) -> list[dict]:
    out = []
    pairs = {}
    if ests and valid:
        C = np.array([[np.linalg.norm(e["t"] - img["gts"][g]["cam_t_m2c"]) for g in valid] for e in ests])
        for i, j in zip(*linear_sum_assignment(C)):
            pairs[valid[j]] = ests[i]
    for gid in valid:
        g = img["gts"][gid]
        rec = {"scene_id": tgt["scene_id"], "im_id": tgt["im_id"], "gt_id": gid, "obj_id": tgt["obj_id"],
               "diameter": m.diameter, "symmetric": m.symmetric, "visib_fract": img["infos"][gid]["visib_fract"]}
        e = pairs.get(gid)
        if e is None:
            rec.update(add=np.inf, adi=np.inf, re=np.inf, te=np.inf, proj=np.inf, stem_deg=np.inf, matched=False)
        else:
            Rg, tg = g["cam_R_m2c"], g["cam_t_m2c"]
            rec.update(add=pe.add(e["R"], e["t"], Rg, tg, m.pts), adi=pe.adi(e["R"], e["t"], Rg, tg, m.pts, m.tree),
                       re=pe.re(e["R"], Rg), te=pe.te(e["t"], tg), proj=pe.proj(e["R"], e["t"], Rg, tg, K, m.pts),
                       stem_deg=float(stem.axis_angle_deg(stem.stem_axis(e["R"]), stem.stem_axis(Rg))), matched=True)
        out.append(rec)
    return out


def _spread(v: np.ndarray) -> dict:
    return {"median": float(np.median(v)) if v.size else None, "p90": float(np.percentile(v, 90)) if v.size else None}


def stem_and_translation(per_instance: list[dict]) -> dict:
    """{stem_axis_err_deg: {median, p90, within_15, matched, instances, population}, t_err_mm: {median, p90,
    within_10pct_diameter, ...}} (see the module docstring; within_* in percent of ``instances``)."""
    n = len(per_instance)
    m = [r for r in per_instance if r["matched"]]
    s = np.array([r["stem_deg"] for r in m], float)
    te = np.array([r["te"] for r in m], float)
    d = np.array([r["diameter"] for r in m], float)
    pop = ("median, p90: the {k} matched (paired) GT instances; {w}: percent of all {n} valid GT instances (BOP19 "
           "targets, visib_fract >= 0.1), an unmatched one counting as outside")
    pct = (lambda k: 100.0 * k / n if n else None)
    return {"stem_axis_err_deg": {**_spread(s), "within_15": pct(int(np.sum(s < STEM_WITHIN_DEG))), "matched": len(m),
                                  "instances": n, "population": pop.format(k=len(m), w="within_15", n=n)},
            "t_err_mm": {**_spread(te), "within_10pct_diameter": pct(int(np.sum(te < ADD_FRACTION * d))), "matched": len(m),
                         "instances": n, "population": pop.format(k=len(m), w="within_10pct_diameter", n=n)}}


def accuracy_table(per_instance: list[dict], classes=None) -> dict:
    """{class name | "mean": {ADD, ADD-S, ADD(-S), 5cm5deg, proj5px, instances}} in %, per class of
    ``classes`` (a ClassMap; default obj 1 ripe, 2 unripe): every size model of a class counts for it."""
    table = {}
    name = (lambda o: class_name(o, classes))
    for c in dict.fromkeys(name(o) for o in sorted({r["obj_id"] for r in per_instance})):
        rs = [r for r in per_instance if name(r["obj_id"]) == c]
        d = np.array([r["diameter"] for r in rs])
        add, adi = np.array([r["add"] for r in rs]), np.array([r["adi"] for r in rs])
        sym = np.array([r["symmetric"] for r in rs])
        re_, te_ = np.array([r["re"] for r in rs]), np.array([r["te"] for r in rs])
        table[c] = {
            "ADD": 100 * float(np.mean(add < ADD_FRACTION * d)),
            "ADD-S": 100 * float(np.mean(adi < ADD_FRACTION * d)),
            "ADD(-S)": 100 * float(np.mean(np.where(sym, adi, add) < ADD_FRACTION * d)),
            "5cm5deg": 100 * float(np.mean((te_ < 50.0) & (re_ < 5.0))),
            "proj5px": 100 * float(np.mean(np.array([r["proj"] for r in rs]) < 5.0)),
            "instances": len(rs),
        }
    if table:
        keys = ("ADD", "ADD-S", "ADD(-S)", "5cm5deg", "proj5px")
        table["mean"] = {k: float(np.mean([v[k] for v in table.values()])) for k in keys}
        table["mean"]["instances"] = sum(v["instances"] for k, v in table.items() if k != "mean")
    return table


def mspd_bounded(est, g, K, m, syms, sp, boxes, scale_px: float) -> float:
    """MSPD (px at 640 px width) of one estimate against one GT, or inf when the gap between the image
    boxes of the estimate's model box and the GT's symmetric-points box (:func:`pe.projected_hull_box`,
    a lower bound of MSPD) is above the largest threshold, so the pair can match at no threshold."""
    be = pe.projected_hull_box(K, est["R"], est["t"], boxes[0])
    bg = pe.projected_hull_box(K, g["cam_R_m2c"], g["cam_t_m2c"], boxes[1])
    if be is not None and bg is not None and pe.box_gap(be, bg) * scale_px >= max(MSPD_THRESHOLDS):
        return np.inf
    return pe.mspd(est["R"], est["t"], g["cam_R_m2c"], g["cam_t_m2c"], K, m.pts, syms, sp) * scale_px


def vsd_pair(est, g, depth, K, m, render_shift: float = 0.0) -> list[float]:
    """VSD of one estimate against one GT at every tau, with the toolkit's skip: 1 at every tau when the
    projected bounding spheres (radius = diameter / 2) do not overlap. ``render_shift`` (px): see
    :func:`hwangmod.evaluate.pose_error.vsd` (0 = hwangmod's pixel centres, -0.5 = the toolkit's renderer)."""
    if not pe.overlapping_sphere_projections(0.5 * m.diameter, est["t"], g["cam_t_m2c"]):
        return [1.0] * len(VSD_TAUS)
    return pe.vsd(est["R"], est["t"], g["cam_R_m2c"], g["cam_t_m2c"], depth, K, (m.pts, m.faces), m.diameter,
                  VSD_DELTA, VSD_TAUS, render_shift=render_shift)


def _times(results) -> dict:
    """The toolkit's average time per image: one time per image (the first row's), their mean in s, or
    -1 when any row has a negative time (unknown), as ``eval_bop19_pose.py`` reports it."""
    t, available = {}, True
    for r in results:
        t.setdefault((r["scene_id"], r["im_id"]), r["time"])
        available &= r["time"] >= 0
    mean = float(np.mean(list(t.values()))) if t and available else -1.0
    return {"images": len(t), "available": bool(t) and available, "mean_s": mean,
            "fps": float(1.0 / mean) if mean > 0 else None}


def format_report(rep: dict) -> str:
    lines = ["class    ADD@10%  ADD-S@10%  ADD(-S)@10%  5cm5°   2D5px   instances"]
    for name, v in rep["accuracy"].items():
        lines.append(f"{name:<8} {v['ADD']:6.1f}%  {v['ADD-S']:8.1f}%  {v['ADD(-S)']:10.1f}%  {v['5cm5deg']:5.1f}%  "
                     f"{v['proj5px']:5.1f}%  {v['instances']}")
    for key, w, unit in (("stem_axis_err_deg", "within_15", "deg"), ("t_err_mm", "within_10pct_diameter", "mm")):
        e = rep.get(key)
        if e:
            med = "-" if e["median"] is None else f"{e['median']:.1f} {unit}"
            p90 = "-" if e["p90"] is None else f"{e['p90']:.1f} {unit}"
            wv = "-" if e[w] is None else f"{e[w]:.1f}%"
            lines.append(f"{key}: median {med}, p90 {p90} over {e['matched']} matched; {w} {wv} of {e['instances']} "
                         "GT instances (visib >= 0.1)")
    b = rep["bop19"]
    lines.append("BOP19: " + "  ".join(f"{k} {v:.3f}" for k, v in b.items()))
    t = rep["times"]
    if t["fps"]:
        lines.append(f"time: {t['mean_s'] * 1000:.1f} ms per image ({t['fps']:.1f} FPS) over {t['images']} images")
    elif not t["available"]:
        lines.append(f"time: -1 (a negative time in the results marks it unknown, as the toolkit) over {t['images']} images")
    lines += [f"note: {n}" for n in rep.get("notes", [])]
    return "\n".join(lines)


def run(results_path, dataset, split, vsd=True) -> dict:
    from hwangmod.evaluate.results import load_results

    return evaluate_poses(load_results(results_path), load_split(dataset, split), vsd=vsd)


def write_plots(rep: dict, out_dir) -> list:
    """accuracy vs threshold (ADD, ADD-S as a fraction of the diameter; MSSD/MSPD recall) and error
    histograms (ADD-S / diameter, rotation, translation) as PNG."""
    from pathlib import Path

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    inst, names = rep["instances"], rep.get("class_names", {})
    fr = np.linspace(0, 0.3, 61)
    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    for o in sorted({r["obj_id"] for r in inst}):
        rs = [r for r in inst if r["obj_id"] == o]
        d = np.array([r["diameter"] for r in rs])
        for key, ls in (("add", "-"), ("adi", "--")):
            e = np.array([r[key] for r in rs]) / d
            ax[0].plot(fr, [100 * np.mean(e < f) for f in fr], ls, label=f"{names.get(o, class_name(o))} {'ADD' if key == 'add' else 'ADD-S'}")
    ax[0].axvline(ADD_FRACTION, color="k", lw=0.8)
    ax[0].set_title(f"ADD / ADD-S accuracy vs threshold ({len(inst)} GT instances)")
    ax[0].set_xlabel("threshold (fraction of diameter)")
    ax[0].set_ylabel("accuracy (%)")
    ax[0].legend(fontsize=8)
    ax[1].plot(list(rep["recall_mssd"]), [100 * v for v in rep["recall_mssd"].values()], "o-", label="MSSD (x diameter)")
    ax2 = ax[1].twiny()
    ax2.plot(list(rep["recall_mspd"]), [100 * v for v in rep["recall_mspd"].values()], "s-", color="C1", label="MSPD (px)")
    ax[1].set_ylabel("BOP19 recall (%)")
    ax[1].set_title("BOP19 recall vs threshold: MSSD (bottom axis), MSPD (top axis)", fontsize=9, pad=18)
    ax[1].legend(loc="lower right", fontsize=8)
    ax2.legend(loc="center right", fontsize=8)
    fig.tight_layout()
    paths = [out / "pose_accuracy.png"]
    fig.savefig(paths[0], dpi=90)
    plt.close(fig)
    fig, ax = plt.subplots(1, 4, figsize=(15, 3.6))
    matched = [r for r in inst if r["matched"]]
    for a, key, label, title in ((ax[0], "adi", "ADD-S / diameter", "ADD-S"),
                                 (ax[1], "re", "rotation error (deg)", "rotation error"),
                                 (ax[2], "stem_deg", "stem axis error (deg)", "stem axis error"),
                                 (ax[3], "te", "translation error (mm)", "translation error")):
        v = np.array([r.get(key, np.nan) / (r["diameter"] if key == "adi" else 1.0) for r in matched])
        v = v[np.isfinite(v)]
        if v.size:
            a.hist(v, bins=30)
        a.set_title(f"{title} ({v.size} matched of {len(inst)})", fontsize=10)
        a.set_xlabel(label)
        a.set_ylabel("instances")
    fig.suptitle("pose errors of the matched GT instances")
    fig.tight_layout()
    paths.append(out / "pose_errors.png")
    fig.savefig(paths[1], dpi=90)
    plt.close(fig)
    return paths
