"""Outdoor light pictures and costs (issue 14): scenes/canopy.toml scene 0, view 0, at 320 x 240, 32 spp.

    python bench/sky_pictures.py [--runs N]  # docs/images/realism/sky_before.png and sky_after.png + timings
    python bench/sky_pictures.py --calibrate  # the physical sky's brightness against the uniform sky

``sky_before.png`` is today's uniform sky; ``sky_after.png`` a 2 x 2 grid (each 320 x 240) of the same scene (its background forced to the open sky, so the sky is seen)
under the physical sky at 08:00, 12:00 and 17:00 local solar time (21 June, latitude 30 deg) and overcast.
Timings: build + render of one image, fresh scene each run, uniform vs physical vs overcast sky, interleaved,
``--runs`` runs each (threads 1): wall and process CPU seconds (CPU time is less hurt by a shared machine).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "tests"))

OUT = REPO / "docs" / "images" / "realism"
VARIANTS = {  # label -> [lights] keys
    "08:00": {"sky": ["physical"], "time_of_day_h": [8.0, 8.0]},
    "12:00": {"sky": ["physical"], "time_of_day_h": [12.0, 12.0]},
    "17:00": {"sky": ["physical"], "time_of_day_h": [17.0, 17.0]},
    "overcast": {"sky": ["overcast"], "time_of_day_h": [12.0, 12.0]},
}
COMMON = {"latitude_deg": [30.0, 30.0], "day_of_year": [172, 172]}


def _setup(width, height, samples):
    import bpy  # noqa: F401  (before pymeshlab)

    from conftest import write_job
    from hwangmod.farm.job import load_job
    from hwangmod.scene.assets import load_assets

    with tempfile.TemporaryDirectory(prefix="hwangmod-sky-") as tmp:
        job = load_job(write_job(tmp, scene="canopy", width=width, height=height, samples=samples))
    return job, load_assets(job.job["models"], job.job["occluders"], [1, 2])


def _spec(job, assets, keys=None):
    from hwangmod.scene.sampler import sample_scene

    p = {s: dict(v) for s, v in job.preset.items()}
    p["background"]["kinds"] = ["sky"]  # no dome: the sky itself is seen behind the canopy
    if keys:
        p["lights"].update(COMMON, **keys)
    return sample_scene(p, job.sampling(), assets, 0)


def _cpu():
    import resource

    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def _render(renderer, spec, assets):
    """-> (rgb, wall s, process CPU s) of one build + render."""
    t0, c0 = time.perf_counter(), _cpu()
    renderer.build(spec, assets)
    rgb = renderer.render_view(spec["views"][0])["rgb"]
    return rgb, time.perf_counter() - t0, _cpu() - c0


def _save_png(path, bgr):
    """A 256-colour PNG (Pillow's median cut) to keep the docs' pictures small."""
    from PIL import Image

    Image.fromarray(np.ascontiguousarray(bgr[..., ::-1])).quantize(256).save(path, optimize=True)


def pictures(runs: int):
    import cv2

    from hwangmod.render.blender import BlenderRenderer

    job, assets = _setup(320, 240, 32)
    cfg = dict(job.render, threads=1, denoiser="none", adaptive_threshold=0.0)
    r = BlenderRenderer(cfg)
    OUT.mkdir(parents=True, exist_ok=True)
    before, *_ = _render(r, _spec(job, assets), assets)
    _save_png(OUT / "sky_before.png", before[..., ::-1])
    tiles = []
    for label, keys in VARIANTS.items():
        spec = _spec(job, assets, keys)
        rgb, *_ = _render(r, spec, assets)
        rgb = np.ascontiguousarray(rgb[..., ::-1])
        sun = spec["lights"]["sun"]
        text = f"{label}  sun {sun['elevation_deg']:.0f} deg"
        cv2.putText(rgb, text, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(rgb, text, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
        tiles.append(rgb)
        print(label, json.dumps({k: round(v, 2) if isinstance(v, float) else v for k, v in spec["lights"]["sky"].items()}),
              "sun", round(sun["elevation_deg"], 1), round(sun["azimuth_deg"], 1), round(sun["strength"], 2))
    grid = np.vstack([np.hstack(tiles[:2]), np.hstack(tiles[2:])])
    _save_png(OUT / "sky_after.png", grid)
    times = {"uniform": [], "physical": [], "overcast": []}
    for _ in range(runs):
        for name, keys in (("uniform", None), ("physical", VARIANTS["12:00"]), ("overcast", VARIANTS["overcast"])):
            times[name].append(_render(r, _spec(job, assets, keys), assets)[1:])
    if not runs:
        return
    print("build + render s per image (320x240, 32 spp, 1 thread), runs:", runs)
    for name, t in times.items():
        w, c = np.array(t).T
        print(f"  {name:9s} wall min {w.min():.2f} median {np.median(w):.2f} max {w.max():.2f}   "
              f"CPU min {c.min():.2f} median {np.median(c):.2f} max {c.max():.2f}")


def calibrate():
    """White horizontal plane, orthographic top view, no bounces, sky only: its mean radiance under the
    physical sky (sun disc off) at several sun elevations relative to the uniform sky (both strength 1)."""
    import bpy

    from hwangmod.render import world

    tmp = tempfile.TemporaryDirectory(prefix="hwangmod-sky-")

    def measure(lights):
        bpy.ops.wm.read_factory_settings(use_empty=True)
        sc = bpy.context.scene
        sc.render.engine, sc.cycles.samples, sc.cycles.max_bounces = "CYCLES", 64, 0
        sc.render.threads_mode, sc.render.threads = "FIXED", 1
        sc.render.resolution_x = sc.render.resolution_y = 16
        world.world(bpy, lights, {"kind": "sky"})
        bpy.ops.mesh.primitive_plane_add(size=2)
        m = bpy.data.materials.new("m")
        m.use_nodes = True
        bsdf = m.node_tree.nodes["Principled BSDF"]
        bsdf.inputs["Base Color"].default_value = (1, 1, 1, 1)
        bsdf.inputs["Roughness"].default_value = 1.0
        bpy.context.object.active_material = m
        cam = bpy.data.cameras.new("c")
        cam.type, cam.ortho_scale = "ORTHO", 0.5
        co = bpy.data.objects.new("c", cam)
        sc.collection.objects.link(co)
        sc.camera, co.location = co, (0, 0, 3)
        sc.view_settings.view_transform = "Standard"
        sc.render.image_settings.file_format = "OPEN_EXR"
        path = Path(tmp.name) / "calib.exr"
        sc.render.filepath = str(path)
        bpy.ops.render.render(write_still=True)
        img = bpy.data.images.load(str(path))
        a = np.array(img.pixels[:]).reshape(16, 16, 4)[..., :3]
        bpy.data.images.remove(img)
        return a.mean()

    sun = {"elevation_deg": 45.0, "azimuth_deg": 0.0, "strength": 0.0, "color": [1, 1, 1]}
    u = measure({"sun": sun, "sky_strength": 1.0, "points": []})
    print(f"uniform sky: {u:.4f}")
    for el in (5, 15, 45, 80):
        p = measure({"sun": dict(sun, elevation_deg=float(el)), "sky_strength": 1.0 / world.PHYSICAL_SKY_SCALE,
                     "points": [], "sky": {"model": "physical", "exposure_ev": 0.0}})
        print(f"physical sky, sun at {el:2d} deg: {p:.4f}  x{p / u:.2f} of the uniform sky (unscaled)")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calibrate", action="store_true")
    ap.add_argument("--runs", type=int, default=3)
    a = ap.parse_args()
    calibrate() if a.calibrate else pictures(a.runs)
