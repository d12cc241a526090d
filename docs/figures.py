"""Regenerate the example figures of docs/ (needs hwangmod[render]): .venv/bin/python docs/figures.py

Renders jobs/demo.toml into a temporary folder, then writes docs/images/render_example.png (RGB, depth,
amodal masks, visible masks side by side for two views), docs/images/stats_example.png and
docs/images/meshes.png (thumbnails of the default models and occluders, rasterised).
"""

import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np

REPO = Path(__file__).resolve().parents[1]
OUT = REPO / "docs" / "images"


def _colour_masks(masks, shape):
    rng = np.random.default_rng(0)
    im = np.zeros((*shape, 3), np.uint8)
    for m in masks:
        im[m] = rng.integers(60, 255, 3)
    return im


def render_example(root: Path):
    from hwangmod.bop import images, jsonio, layout

    sl = layout.DatasetLayout(root).scene("train_pbr", 0)
    gt = jsonio.load_scene_gt(sl.scene_gt)
    rows = []
    for im_id in sorted(gt)[:2]:
        rgb = images.load_rgb(sl.rgb(im_id))
        d = images.load_depth(sl.depth(im_id), 0.1)
        valid = d > 0
        dn = np.zeros(d.shape, np.uint8)
        if valid.any():
            lo, hi = np.percentile(d[valid], [1, 99])
            dn[valid] = np.clip(255 * (1 - (d[valid] - lo) / max(hi - lo, 1)), 0, 255).astype(np.uint8)
        depth = cv2.applyColorMap(dn, cv2.COLORMAP_VIRIDIS)[..., ::-1]
        depth[~valid] = 0
        m = [images.load_mask(sl.mask(im_id, g)) for g in range(len(gt[im_id]))]
        v = [images.load_mask(sl.mask_visib(im_id, g)) for g in range(len(gt[im_id]))]
        rows.append(np.hstack([rgb, depth, _colour_masks(m, rgb.shape[:2]), _colour_masks(v, rgb.shape[:2])]))
    cv2.imwrite(str(OUT / "render_example.png"), np.vstack(rows)[..., ::-1])


def mesh_thumbnails():
    from hwangmod.bop.ply import read_ply_strict
    from hwangmod.core.geometry import intrinsics, look_at
    from hwangmod.mesh.io import load_mesh
    from hwangmod.core.raster import rasterize

    raw = sorted((REPO / "meshes" / "raw").glob("*.ply"))
    paths = raw + sorted((REPO / "meshes" / "models").glob("*.ply")) + sorted((REPO / "meshes" / "occluders").glob("*.ply"))
    tiles = []
    for p in paths:
        m = load_mesh(p) if p in raw else read_ply_strict(p)
        c = (m.vertices.min(0) + m.vertices.max(0)) / 2
        r = float(np.linalg.norm(m.vertices - c, axis=1).max())
        R, t = look_at(c + np.array([1.2 * r, -1.2 * r, 1.4 * r]), c)
        K = intrinsics(160.0, 160.0, 79.5, 79.5)
        vc = m.vertices @ R.T + t
        depth, idx = rasterize(K, 160, 160, [(vc, m.faces)])
        im = np.full((160, 160, 3), 255, np.uint8)
        if m.colors is not None:
            # colour each pixel by the nearest projected vertex
            uv = (vc @ K.T)[:, :2] / vc[:, 2:3]
            ys, xs = np.nonzero(idx)
            from scipy.spatial import cKDTree

            near = cKDTree(uv).query(np.stack([xs, ys], 1))[1]
            shade = 0.55 + 0.45 * (1 - (depth[ys, xs] - depth[ys, xs].min()) / max(np.ptp(depth[ys, xs]), 1e-6))
            im[ys, xs] = np.clip(m.colors[near][:, :3] * shade[:, None], 0, 255).astype(np.uint8)
        else:
            im[idx > 0] = (90, 140, 60)
        cv2.putText(im, p.stem, (4, 154), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
        tiles.append(im)
    cv2.imwrite(str(OUT / "meshes.png"), np.hstack(tiles)[..., ::-1])


def tracking_strip(d: Path):
    """A rendered approach sequence, tracked from the GT boxes: 4 annotated frames side by side."""
    job = d / "seq.toml"
    job.write_text((REPO / "jobs" / "demo.toml").read_text()
                   .replace('"../', f'"{REPO}/')
                   .replace("scenes = 3", "scenes = 1").replace("views = 2", "views = 8").replace("seed = 2024", "seed = 11")
                   + '\n[sequence]\nenabled = true\ntrajectory = "approach"\nstart_mm = 700.0\nend_mm = 120.0\n')
    root = d / "seq"
    subprocess.run([sys.executable, "-m", "hwangmod", "render", str(job), "--out", str(root), "--no-progress"], check=True)
    subprocess.run([sys.executable, "-m", "hwangmod", "track", str(root), "--split", "train_pbr", "--from-gt",
                    "--out", str(d / "tracks"), "--min-hits", "1", "--render-video", str(d / "video")], check=True)
    frames = [cv2.imread(str(d / "video" / f"000000_{k:06d}.png")) for k in (0, 3, 5, 7)]  # navigation ... harvest
    cv2.imwrite(str(OUT / "tracking_strip.png"), np.hstack(frames))


if __name__ == "__main__":
    OUT.mkdir(parents=True, exist_ok=True)
    mesh_thumbnails()
    if "--meshes-only" in sys.argv:
        sys.exit(0)
    if "--tracking-only" in sys.argv:
        with tempfile.TemporaryDirectory() as d:
            tracking_strip(Path(d))
        sys.exit(0)
    with tempfile.TemporaryDirectory() as d:
        root = Path(d) / "demo"
        subprocess.run([sys.executable, "-m", "hwangmod", "render", str(REPO / "jobs" / "demo.toml"), "--out", str(root),
                        "--scenes", "1", "--no-progress"], check=True)
        render_example(root)
        subprocess.run([sys.executable, "-m", "hwangmod", "stats", str(root), "--plots", d], check=True,
                       stdout=subprocess.DEVNULL)
        shutil.copyfile(Path(d) / "train_pbr_stats.png", OUT / "stats_example.png")
        tracking_strip(Path(d))
    print("wrote", *sorted(p.name for p in OUT.iterdir()))
