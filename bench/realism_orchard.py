"""The before/after pictures of the orchard feature for docs/realism.md (Cycles, 320x240, 32 spp).

before: view 0 of scene 0 of the canopy preset (what the repository rendered before the orchard layout);
after: one view of the orchard preset (``--scene``/``--view``). Written as PNG, straight from the render's
Combined pass, to docs/images/realism/orchard_before.png and orchard_after.png.
Run: .venv/bin/python bench/realism_orchard.py [--scene 5 --view 1]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))



def render(preset: str, scene: int, view: int, tmp: Path):
    import bpy  # noqa: F401  (before anything that might import pymeshlab)

    from hwangmod.farm.job import job_toml, load_job
    from hwangmod.farm.runner import job_obj_ids
    from hwangmod.render.blender import BlenderRenderer
    from hwangmod.scene.assets import load_assets
    from hwangmod.scene.presets import load_preset
    from hwangmod.scene.sampler import sample_scene

    p = tmp / f"{preset}.toml"
    p.write_text(job_toml(
        job={"name": "realism", "scenes": 8, "views": 2, "seed": 1, "scene": REPO / "scenes" / f"{preset}.toml",
             "output": tmp / preset, "models": REPO / "meshes" / "models", "occluders": REPO / "meshes" / "occluders"},
        render={"width": 320, "height": 240, "samples": 32, "adaptive_threshold": 0.0, "denoiser": "oidn"}))
    job = load_job(p)
    j = job.job
    assets = load_assets(j["models"], j["occluders"], job_obj_ids(job), j["models_eval"], job.path)
    spec = sample_scene(load_preset(j["scene"]), job.sampling(), assets, scene)
    r = BlenderRenderer(job.render)
    r.build(spec, assets)
    return r.render_view(spec["views"][view])["rgb"]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--scene", type=int, default=5)
    ap.add_argument("--view", type=int, default=1)
    args = ap.parse_args()
    import imageio.v3 as iio

    out = REPO / "docs" / "images" / "realism"
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as d:
        iio.imwrite(out / "orchard_before.png", render("canopy", 0, 0, Path(d)))
        iio.imwrite(out / "orchard_after.png", render("orchard", args.scene, args.view, Path(d)))
    print("wrote", out / "orchard_before.png", out / "orchard_after.png")


if __name__ == "__main__":
    main()
