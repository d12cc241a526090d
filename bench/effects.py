"""Benchmark: camera effects (hwangmod/sensor/effects.py) per 640x480 image, each effect alone and all together.

Input: view 0 of scene 0 of a volume-preset sequence job (approach trajectory, 4 frames) rendered once,
untimed, with the bpy-free raster engine (its rgb_linear, planar depth and the frame's camera motion), so
the effects see real depth edges. Each row times ``apply_effects`` with only that effect's parameters (the
sampled ones of the job's defaults, DoF with the D435 defaults and with a stronger lens), ``quantise`` the
final ``linear_to_srgb8``; "all" is every effect (D435 DoF) plus the quantisation, i.e. the runner's whole
"effects" stage per image. JPEG quality only changes the encoder's setting and costs nothing extra.
Every figure: ms per image, min / median / max over ``--runs`` runs (each run one call).
Run: .venv/bin/python bench/effects.py [--runs 5]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(Path(__file__).parent))
from _common import report, spread  # noqa: E402
from hwangmod.farm.job import job_toml, load_job  # noqa: E402
from hwangmod.render.exr import linear_to_srgb8  # noqa: E402
from hwangmod.render.raster_engine import RasterEngine  # noqa: E402
from hwangmod.scene.sampler import sample_scene  # noqa: E402
from hwangmod.sensor import effects as fx  # noqa: E402

EFFECTS = ("noise", "exposure", "white_balance", "vignetting", "depth_of_field", "motion_blur", "jpeg")


def scene_inputs(tmp: Path):
    job = tmp / "job.toml"
    job.write_text(job_toml(job={"scenes": 1, "views": 4, "scene": REPO / "scenes/volume.toml",
                                 "models": REPO / "meshes/models", "occluders": REPO / "meshes/occluders",
                                 "output": tmp / "out"},
                            render={"engine": "raster"},
                            sequence={"enabled": True, "start_mm": 500.0, "end_mm": 300.0},
                            effects=dict.fromkeys(EFFECTS, True)))
    spec = load_job(job)
    assets = spec.assets()
    scene = sample_scene(spec.preset, spec.sampling(), assets, 0)
    eng = RasterEngine(spec.render)
    eng.build(scene, assets)
    p = eng.render_view(scene["views"][0])
    params = fx.sample_effects(spec.effects, np.random.default_rng(0), sequence=True)
    return spec, scene, p, params


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        spec, scene, p, params = scene_inputs(Path(tmp))
    K = scene["image"]["K"]
    motion = fx.frame_motion(scene["views"], 0)
    strong = {"focal_length_mm": 6.0, "f_number": 1.4, "focus_mm": 400.0}
    blur_px = float(np.abs(fx.image_motion(p["depth_mm"], K, *motion, params["shutter"] / 2)).max() * 2)
    cases = {
        "noise": {k: params[k] for k in ("full_well_e", "read_noise_e", "noise_seed")},
        "exposure": {"exposure_ev": params["exposure_ev"]},
        "white_balance": {"wb_gains": params["wb_gains"]},
        "vignetting": {"vignetting_corner": params["vignetting_corner"]},
        "depth_of_field (D435: f 1.88 mm, f/2, 500 mm)": {"dof": params["dof"]},
        "depth_of_field (f 6 mm, f/1.4, 400 mm)": {"dof": strong},
        f"motion_blur (shutter {params['shutter']:.2f}, {blur_px:.0f} px)": {"shutter": params["shutter"]},
    }
    lin = p["rgb_linear"]
    rows, raw = [], {}

    def timed(fn):
        out = []
        for _ in range(a.runs):
            t = time.perf_counter()
            fn()
            out.append((time.perf_counter() - t) * 1000.0)
        return out

    for name, prm in cases.items():
        raw[name] = timed(lambda prm=prm: fx.apply_effects(lin, p["depth_mm"], prm, K, motion))
    raw["quantise (linear_to_srgb8)"] = timed(lambda: linear_to_srgb8(lin))
    raw["all (no DoF/motion blur) + quantise"] = timed(lambda: linear_to_srgb8(fx.apply_effects(
        lin, p["depth_mm"], {k: v for k, v in params.items() if k not in ("dof", "shutter")}, K, motion)))
    raw["all + quantise"] = timed(lambda: linear_to_srgb8(fx.apply_effects(lin, p["depth_mm"], params, K, motion)))
    for name, v in raw.items():
        s = spread(v)
        rows.append({"effect": name, "runs": s["runs"], "min ms": round(s["min"], 1), "median ms": round(s["median"], 1),
                     "max ms": round(s["max"], 1)})
    report("effects", rows, {"image": "640x480, volume preset sequence frame 0 (raster engine)", "params": params,
                             "raw_ms": raw})


if __name__ == "__main__":
    main()
