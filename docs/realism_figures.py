"""Regenerate the pictures of docs/realism.md and the README (needs hwangmod[render]).

    .venv/bin/python docs/realism_figures.py [--preset orchard] [--samples 32]

Writes, under docs/images/realism/: ``aa_before.png`` / ``aa_after.png`` (one canopy view rendered with
the old 0.01 px filter and the new Blackman-Harris 1.5 px, a 3x nearest-neighbour crop so the pixels show),
``orchard_contact.jpg`` (12 views of the preset with the default job's camera effects, 4 x 3, 320x240 each), ``orchard_overlay.png`` (one
view with its visible masks outlined and its amodal masks dashed in), and docs/images/orchard_example.png
(the README's picture: RGB beside the mask overlay). Every picture comes from a job rendered here from
a fixed seed, so reruns give the same pictures. The other features' before/after pairs are made by their
own scripts (listed in docs/realism.md).

``--only hedgerow`` (issue 28 item 5): the mature hedgerow and the sapling orchard rendered from the same job
(seed 11, 6 scenes x 2 views, ``--size`` 240x180, ``--samples``, OIDN, the camera effects above):
``hedgerow_before.png`` / ``hedgerow_after.png`` (scene 0, view 0 of each: the same seed and view),
``hedgerow_contact.jpg`` (the hedgerow's 12 views, 4 x 3), and the domain-gap report of the hedgerow
against the sapling's COCO export (``hwangmod stats --against``: ``hedgerow_gap.png``, its table printed
and written to ``hedgerow_gap.json``).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
OUT = REPO / "docs" / "images" / "realism"


def _job(d: Path, name: str, preset: str, scenes: int, views: int, w: int, h: int, spp: int, extra: str = "",
         seed: int = 11) -> Path:
    models = REPO / ("meshes/sizes/models" if (REPO / "meshes/sizes/models").is_dir() and preset.startswith("orchard")
                     else "meshes/models")
    p = d / f"{name}.toml"
    p.write_text(f"""
[job]
scenes = {scenes}
views = {views}
seed = {seed}
scene = "{REPO / 'scenes' / (preset + '.toml')}"
output = "{d / name}"
models = "{models}"
occluders = "{REPO / 'meshes/occluders'}"
[render]
width = {w}
height = {h}
samples = {spp}
denoiser = "oidn"
{extra}
""")
    return p


EFFECTS = """
[effects]
noise = true
exposure = true
white_balance = true
vignetting = true
depth_of_field = true
"""  # the camera effects of jobs/hwangmod-virtual.toml (its JPEG range aside: the contact sheet is PNG)


def _harvest_range_views(root: Path) -> int:
    """How many images have a ground-truth fruit centre closer than the harvest range to the camera."""
    from hwangmod.bop import jsonio, layout
    from hwangmod.core.classes import HARVEST_RANGE_MM

    dl, n = layout.DatasetLayout(root), 0
    for sid in dl.scene_ids("train_pbr"):
        gt = jsonio.load_scene_gt(dl.scene("train_pbr", sid).scene_gt)
        n += sum(any(np.linalg.norm(g["cam_t_m2c"]) < HARVEST_RANGE_MM for g in gts) for gts in gt.values())
    return n


def _views(root: Path):
    """(rgb, [visible masks], [amodal masks]) of every image of the dataset's train_pbr split."""
    from hwangmod.bop import images, jsonio, layout

    dl = layout.DatasetLayout(root)
    for sid in dl.scene_ids("train_pbr"):
        sl = dl.scene("train_pbr", sid)
        gt = jsonio.load_scene_gt(sl.scene_gt)
        for im_id in sorted(gt):
            n = len(gt[im_id])
            yield (images.load_rgb(sl.rgb(im_id)), [images.load_mask(sl.mask_visib(im_id, g)) for g in range(n)],
                   [images.load_mask(sl.mask(im_id, g)) for g in range(n)])


def overlay(rgb, visib, amodal):
    """Visible masks tinted and outlined in a colour per instance; amodal outlines dashed (every other px)."""
    rng = np.random.default_rng(0)
    im = rgb.astype(float).copy()
    for v, a in zip(visib, amodal):
        c = rng.integers(80, 256, 3).astype(float)
        im[v] = 0.55 * im[v] + 0.45 * c
        for m, dashed in ((v, False), (a, True)):
            cs, _ = cv2.findContours(m.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
            for cnt in cs:
                pts = cnt[:, 0][::2] if dashed else cnt[:, 0]
                im[pts[:, 1], pts[:, 0]] = c if dashed else 255
    return np.clip(im, 0, 255).astype(np.uint8)


def _save(path: Path, rgb):
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), rgb[..., ::-1], [cv2.IMWRITE_PNG_COMPRESSION, 9])


def antialiasing(d: Path, spp: int):
    from hwangmod.farm.runner import render_job

    crops = []
    for name, fw in (("aa_narrow", 0.01), ("aa_wide", 1.5)):
        job = _job(d, name, "canopy", 1, 1, 320, 240, spp, f"filter_width = {fw}", seed=4)
        render_job(job, progress=False)
        rgb, visib, _ = next(_views(d / name))
        ys, xs = np.nonzero(np.any(visib, axis=0)) if visib else (np.array([120]), np.array([160]))
        cy, cx = int(np.median(ys)), int(np.median(xs))
        y0, x0 = np.clip(cy - 40, 0, 240 - 80), np.clip(cx - 53, 0, 320 - 107)
        crops.append(cv2.resize(rgb[y0:y0 + 80, x0:x0 + 107], (321, 240), interpolation=cv2.INTER_NEAREST))
    _save(OUT / "aa_before.png", crops[0])
    _save(OUT / "aa_after.png", crops[1])


def orchard(d: Path, preset: str, spp: int):
    from hwangmod.farm.runner import render_job

    job = _job(d, "contact", preset, 6, 2, 320, 240, spp, EFFECTS)
    render_job(job, progress=False)
    views = list(_views(d / "contact"))[:12]
    near = _harvest_range_views(d / "contact")
    print(f"{near} of {len(views)} views have a fruit within the harvest range (< 300 mm)")
    tiles = [v[0] for v in views]
    rows = [np.hstack(tiles[i:i + 4]) for i in range(0, 12, 4)]
    sheet = np.vstack(rows)  # JPEG: sensor noise makes a PNG of it 1.6 MB
    cv2.imwrite(str(OUT / "orchard_contact.jpg"), sheet[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, 88])
    best = max(views, key=lambda v: sum(int(m.sum()) for m in v[1]))  # the view showing the most fruit
    ov = overlay(*best)
    _save(OUT / "orchard_overlay.png", ov)
    _save(REPO / "docs" / "images" / "orchard_example.png", np.hstack([best[0], ov]))


def mature_and_sapling() -> tuple[str, str]:
    """(hedgerow, sapling) preset names: scenes/orchard.toml is the hedgerow once orchard_young.toml exists."""
    return ("orchard", "orchard_young") if (REPO / "scenes" / "orchard_young.toml").exists() else ("orchard_hedgerow", "orchard")


def hedgerow(d: Path, spp: int, size: tuple[int, int]):
    import json
    import shutil
    import subprocess

    from hwangmod.farm.runner import render_job

    mature, young = mature_and_sapling()
    first = {}
    for name, preset in (("after", mature), ("before", young)):
        render_job(_job(d, name, preset, 6, 2, *size, spp, EFFECTS), progress=False)
        views = list(_views(d / name))
        first[name] = views[0][0]
        visible = sorted(sum(bool(m.any()) for m in v[1]) for v in views)
        print(f"{preset}: visible fruit per view {visible} (median {np.median(visible):g}), "
              f"{_harvest_range_views(d / name)} of {len(views)} views with a fruit within 300 mm")
        if name == "after":
            tiles = [v[0] for v in views[:12]]
            sheet = np.vstack([np.hstack(tiles[i:i + 4]) for i in range(0, 12, 4)])
            cv2.imwrite(str(OUT / "hedgerow_contact.jpg"), sheet[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, 88])
    _save(OUT / "hedgerow_before.png", first["before"])
    _save(OUT / "hedgerow_after.png", first["after"])
    coco = d / "before_coco"
    py = [sys.executable, "-m", "hwangmod.cli"]
    subprocess.run(py + ["export", "coco", str(d / "before"), str(coco)], check=True, capture_output=True, cwd=REPO)
    r = subprocess.run(py + ["stats", str(d / "after"), "--against", str(coco), "--out", str(d / "gap")],
                       check=True, capture_output=True, text=True, cwd=REPO)
    print(r.stdout)
    shutil.copy(d / "gap" / "domain_gap.png", OUT / "hedgerow_gap.png")
    doc = json.loads((d / "gap" / "domain_gap.json").read_text())
    (OUT / "hedgerow_gap.json").write_text(json.dumps(doc, indent=1))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--preset", default="orchard")
    ap.add_argument("--samples", type=int, default=32)
    ap.add_argument("--size", default="240x180", help="--only hedgerow: WxH of each image")
    ap.add_argument("--only", choices=("aa", "orchard", "hedgerow"), default=None)
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        if a.only in (None, "aa"):
            antialiasing(Path(d), a.samples)
        if a.only in (None, "orchard"):
            orchard(Path(d), a.preset, a.samples)
        if a.only in (None, "hedgerow"):
            hedgerow(Path(d), a.samples, tuple(int(x) for x in a.size.split("x")))


if __name__ == "__main__":
    main()
