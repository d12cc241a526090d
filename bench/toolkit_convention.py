"""Measure the half-pixel difference between hwangmod's pixel centres and the BOP toolkit's renderers.

hwangmod samples pixel i at u = i (OpenCV; the Cycles camera and the CPU rasteriser agree, DESIGN.md).
The toolkit's OpenGL renderers (vispy, cpp, python) sample pixel i at u = i + 0.5. The toolkit is not
installed here, so its renderer is *emulated* with hwangmod's rasteriser and the principal point moved
by -0.5 px (pixel i then shows u = i + 0.5); "the toolkit given cx + 0.5, cy + 0.5" is the rasteriser with
the original K. Everything else follows the toolkit's scripts (calc_gt_masks, calc_gt_info: 3W x 3H
canvas, depth test delta 15 mm against the dataset's depth, distances with the original K;
eval_calc_errors VSD). What the emulation cannot show (vispy's own edge rules, its float32 depth buffer,
near/far planes) is left out and documented in docs/format.md.

For each resolution it renders a small test split of the canopy preset (camera 1-2 m: small fruit) and
reports, over every GT instance with a non-empty silhouette:
  * IoU of the dataset's mask/ PNG with the emulated toolkit re-render, without and with the +0.5 px shift;
  * visib_fract recomputed as calc_gt_info does, minus the dataset's, without and with the shift (with
    the shift, what remains is the depth test against the instance pass), the half pixel alone (the
    two recomputations' difference), and how many instances cross the 0.1 target threshold;
  * per pose pair (each GT against a perturbed estimate, 10 taus): |VSD_hwangmod - VSD_toolkit-emulated|.

Run: .venv/bin/python bench/toolkit_convention.py [--scenes 3 --views 3 --engine raster|cycles]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from _common import report  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
SHIFT = -0.5  # px added to the principal point to emulate the toolkit's renderer
THRESHOLD = 0.1  # visib_fract of a BOP19 test target


def render_split(tmp: Path, width: int, height: int, scenes: int, views: int, engine: str) -> Path:
    from hwangmod.farm.job import job_toml
    from hwangmod.farm.runner import render_job

    job = tmp / f"tk{width}.toml"
    job.write_text(job_toml(
        job={"name": f"tk{width}", "split": "test", "scenes": scenes, "views": views, "seed": 15,
             "scene": REPO / "scenes" / "canopy.toml", "output": tmp / f"out{width}",
             "models": REPO / "meshes" / "models", "occluders": REPO / "meshes" / "occluders"},
        render={"engine": engine, "width": width, "height": height, "samples": 4, "adaptive_threshold": 0.0}))
    render_job(job, progress=False)
    return tmp / f"out{width}"


def shifted(K, s: float) -> np.ndarray:
    K = np.array(K, float)
    K[:2, 2] += s
    return K


def toolkit_gt_info(K, W, H, vc, faces, depth_mm, shift: float):
    """calc_gt_info's mask (image), px_count_all (3W x 3H canvas) and visible mask (depth test, delta
    15 mm, distances with the unshifted K), with the render's principal point moved by ``shift``."""
    from hwangmod.annotate.masks import amodal_canvas
    from hwangmod.bop.gt_info import visib_mask_depth_test
    from hwangmod.core.raster import rasterize

    Kr = shifted(K, shift)
    canvas, _pad = amodal_canvas(Kr, W, H, vc, faces)
    d_obj, _ = rasterize(Kr, W, H, [(vc, faces)])
    visib = visib_mask_depth_test(depth_mm, d_obj, K, 15.0)
    return d_obj > 0, int(canvas.sum()), int(visib.sum())


def iou(a, b) -> float:
    u = np.count_nonzero(a | b)
    return float(np.count_nonzero(a & b) / u) if u else 1.0


def measure(root: Path, split: str = "test", seed: int = 0) -> dict:
    from scipy.spatial.transform import Rotation

    from hwangmod.bop import dataset as bop_dataset
    from hwangmod.bop import layout
    from hwangmod.bop.images import load_depth, load_mask
    from hwangmod.core.geometry import transform
    from hwangmod.evaluate.data import load_split
    from hwangmod.evaluate.poses import vsd_pair

    dl = layout.DatasetLayout(root)
    _, meshes = bop_dataset.load_models(dl.models_dir())
    gt = load_split(root, split)
    rng = np.random.default_rng(seed)
    rows = {k: [] for k in ("iou0", "iou5", "dv0", "dv5", "px", "v_ds", "v0", "v5")}
    dvsd = []
    for (sid, im), img in sorted(gt.images.items()):
        sl = dl.scene(split, sid)
        K = np.asarray(img["K"], float)
        depth = load_depth(sl.depth(im), img["depth_scale"])
        H, W = depth.shape
        for gid, (g, inf) in enumerate(zip(img["gts"], img["infos"])):
            m = meshes[g["obj_id"]]
            vc = transform(g["cam_R_m2c"], g["cam_t_m2c"], m.vertices)
            stored = load_mask(sl.mask(im, gid))
            res = {s: toolkit_gt_info(K, W, H, vc, m.faces, depth, s) for s in (SHIFT, 0.0)}
            if inf["px_count_all"] == 0 or not stored.any():
                continue
            rows["px"].append(inf["px_count_all"])
            rows["v_ds"].append(inf["visib_fract"])
            for s, key in ((SHIFT, "0"), (0.0, "5")):
                mask, px_all, px_vis = res[s]
                rows["iou" + key].append(iou(stored, mask))
                rows["v" + key].append(px_vis / px_all if px_all else 0.0)
            # VSD of a perturbed estimate (2 deg, 3 mm) against this GT, hwangmod vs emulated toolkit
            if inf["visib_fract"] >= THRESHOLD:
                em = gt.models[g["obj_id"]]
                dR = Rotation.from_rotvec(rng.normal(size=3) * np.radians(2.0)).as_matrix()
                est = {"R": dR @ g["cam_R_m2c"], "t": np.asarray(g["cam_t_m2c"], float) + rng.normal(size=3) * 3.0}
                a = np.array(vsd_pair(est, g, depth, K, em))
                b = np.array(vsd_pair(est, g, depth, K, em, render_shift=SHIFT))
                dvsd.append(np.abs(a - b))
    out = {k: np.array(v) for k, v in rows.items()}
    out["dvsd"] = np.array(dvsd)
    return out


def summarise(name: str, r: dict) -> list[dict]:
    v_ds, v0, v5 = r["v_ds"], r["v0"], r["v5"]
    rows = []
    for label, iou_, v in (("toolkit as is (u = i + 0.5)", r["iou0"], v0), ("toolkit, cx/cy + 0.5", r["iou5"], v5)):
        dv = v - v_ds
        rows.append({
            "split": name, "renderer": label, "instances": len(iou_),
            "median px_count_all": float(np.median(r["px"])),
            "IoU min": float(iou_.min()), "IoU median": float(np.median(iou_)),
            "visib_fract diff max |d|": float(np.abs(dv).max()), "median |d|": float(np.median(np.abs(dv))),
            "half-pixel alone max |d|": float(np.abs(v0 - v5).max()),
            "targets lost (>=0.1 -> <0.1)": int(np.sum((v_ds >= THRESHOLD) & (v < THRESHOLD))),
            "targets gained": int(np.sum((v_ds < THRESHOLD) & (v >= THRESHOLD))),
            "VSD pairs": len(r["dvsd"]) if label.startswith("toolkit as") else "",
            "VSD max |d|": float(r["dvsd"].max()) if label.startswith("toolkit as") and len(r["dvsd"]) else "",
            "VSD median |d|": float(np.median(r["dvsd"])) if label.startswith("toolkit as") and len(r["dvsd"]) else "",
        })
    return rows


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", type=int, default=3)
    ap.add_argument("--views", type=int, default=3)
    ap.add_argument("--engine", default="raster", choices=("raster", "cycles"))
    ap.add_argument("--sizes", default="640x480,160x120")
    a = ap.parse_args()
    table, meta = [], {"engine": a.engine, "scenes": a.scenes, "views": a.views, "shift_px": SHIFT}
    with tempfile.TemporaryDirectory() as tmp:
        for size in a.sizes.split(","):
            W, H = map(int, size.split("x"))
            root = render_split(Path(tmp), W, H, a.scenes, a.views, a.engine)
            r = measure(root)
            table += summarise(f"{W}x{H} canopy ({a.engine})", r)
            meta[size] = {"iou_no_shift": r["iou0"].tolist(), "iou_shift": r["iou5"].tolist(),
                          "px_count_all": r["px"].tolist(), "vsd_abs_diff_max_per_pair": r["dvsd"].max(axis=1).tolist()
                          if len(r["dvsd"]) else []}
    report(f"toolkit_convention_{a.engine}", table, meta)
