"""Before/after pictures of fruit variety for docs/realism.md (Cycles, 32 spp, 320x240 each).

    python bench/realism_fruit.py [--out docs/images/realism] [--samples 32]

after  (fruit_after.png): top, five fruit of meshes/sizes over the ripeness index r = 0, 0.3, 0.55, 0.8, 1.0
       and three sizes (0.87, 1.0, 1.15 of the base models); bottom, two close-ups of the peel: the calyx
       and stem stub seen from above, and a fruit with blemishes, a wind scar and sooty mould.
before (fruit_before.png): the same shots with the two models of meshes/models and the peel material
       before issue 14 (vertex colour with a hue shift, a fine noise bump), reproduced here as OLD_PEEL.

Run from the repository root; one Blender process, one thread per render.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hwangmod.core.geometry import intrinsics, look_at  # noqa: E402
from hwangmod.scene.assets import load_assets  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
STRIP = [(4, 0.0, 0.0), (2, 0.3, 0.0), (3, 0.55, 0.05), (1, 0.8, 0.1), (5, 1.0, 0.15)]  # (obj, r, blemish)
BEFORE_OBJ = {4: 2, 2: 2, 3: 1, 1: 1, 5: 1, 6: 2}  # the same classes with today's two models


def old_peel(bpy, name, app):
    """The peel material before issue 14 (hwangmod/render/materials.py at commit 1eefa27)."""
    from hwangmod.render.materials import nodes

    mat, nt, out = nodes(bpy, name)
    attr = nt.nodes.new("ShaderNodeVertexColor")
    attr.layer_name = "Col"
    hsv = nt.nodes.new("ShaderNodeHueSaturation")
    hsv.inputs["Hue"].default_value = 0.5 + app["hue_shift"]
    hsv.inputs["Value"].default_value = app["value_scale"]
    bsdf = nt.nodes.new("ShaderNodeBsdfPrincipled")
    bsdf.inputs["Roughness"].default_value = app["roughness"]
    noise = nt.nodes.new("ShaderNodeTexNoise")
    noise.inputs["Scale"].default_value = 900.0
    bump = nt.nodes.new("ShaderNodeBump")
    bump.inputs["Strength"].default_value = app["bump"]
    bump.inputs["Distance"].default_value = 0.0004
    nt.links.new(attr.outputs["Color"], hsv.inputs["Color"])
    nt.links.new(hsv.outputs["Color"], bsdf.inputs["Base Color"])
    nt.links.new(noise.outputs["Fac"], bump.inputs["Height"])
    nt.links.new(bump.outputs["Normal"], bsdf.inputs["Normal"])
    nt.links.new(bsdf.outputs["BSDF"], out.inputs["Surface"])
    return mat


def _rot_x(deg):
    a = np.radians(deg)
    return np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])


def _app(r, blemish=0.0, scar=0.0, soot=0.0, seed=11.0, model_value=None):
    a = {"hue_shift": 0.0, "value_scale": 1.0, "roughness": 0.42, "bump": 0.15, "ripeness": r, "peel_seed": seed,
         "gland_mm": 1.1, "blemish": blemish, "wind_scar": scar, "sooty_mould": soot, "calyx_mm": 4.5}
    if model_value is not None:
        a["model_value"] = model_value
    return a


def _spec(W, H, K, fruits, eye, target):
    R, t = look_at(np.asarray(eye, float), np.asarray(target, float))
    return {"image": {"width": W, "height": H, "K": K}, "fruits": fruits, "occluders": [],
            "lights": {"sun": {"elevation_deg": 50.0, "azimuth_deg": -60.0, "strength": 3.0, "temperature_k": 5600,
                               "color": [1, 1, 1]}, "sky_strength": 0.6, "points": []},
            "background": {"kind": "sky"}, "views": [{"R_w2c": R, "t_w2c": t, "cycles_seed": 5}]}


def shots(assets, before: bool):
    """[(spec, (y0, x0))] of the three shots composed into one 320x240 picture."""
    from hwangmod.scene.fruit import mean_value

    mv = {o: mean_value(s.mesh.colors) for o, s in assets.models.items()}
    fruits, x = [], -150.0
    for obj, r, bl in STRIP:
        o = BEFORE_OBJ[obj] if before else obj
        d = assets.models_info[o]["diameter"]
        x += d / 2 + 4
        fruits.append({"obj_id": o, "model": "", "R": _rot_x(-35), "t": np.array([x, 0.0, 0.0]),
                       "appearance": _app(r, bl, model_value=mv[o])})
        x += d / 2 + 4
    cx = (fruits[0]["t"][0] + fruits[-1]["t"][0]) / 2
    strip = _spec(320, 120, intrinsics(300.0, 300.0, 159.5, 59.5), fruits, [cx, -420.0, 70.0], [cx, 0.0, 0.0])
    k2 = intrinsics(330.0, 330.0, 79.5, 59.5)
    top = _spec(160, 120, k2, [{"obj_id": 1, "model": "", "R": np.eye(3), "t": np.zeros(3),
                                "appearance": _app(0.85, 0.05, model_value=mv[1])}], [0.0, -55.0, 150.0], [0.0, 0.0, 18.0])
    blem = _spec(160, 120, k2, [{"obj_id": 1, "model": "", "R": _rot_x(-20), "t": np.zeros(3),
                                 "appearance": _app(0.7, 0.35, 0.9, 0.6, seed=37.0, model_value=mv[1])}],
                 [40.0, -190.0, 20.0], [0.0, 0.0, 0.0])
    return [(strip, (0, 0)), (top, (120, 0)), (blem, (120, 160))]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(REPO / "docs" / "images" / "realism"))
    ap.add_argument("--samples", type=int, default=32)
    args = ap.parse_args(argv)
    import imageio.v3 as iio

    from hwangmod.render import materials
    from hwangmod.render.blender import BlenderRenderer

    cfg = {"width": 320, "height": 240, "samples": args.samples, "adaptive_threshold": 0.0, "denoiser": "oidn",
           "light_bounces": 4, "threads": 1, "filter_width": 1.5, "depth_scale": 0.1}
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    new_peel = materials.peel
    for before in (True, False):
        assets = load_assets(REPO / "meshes" / ("models" if before else "sizes/models"), REPO / "meshes" / "occluders",
                             [1, 2] if before else [1, 2, 3, 4, 5, 6])
        materials.peel = old_peel if before else new_peel
        canvas = np.zeros((240, 320, 3), np.uint8)
        for spec, (y0, x0) in shots(assets, before):
            W, H = spec["image"]["width"], spec["image"]["height"]
            ren = BlenderRenderer(dict(cfg, width=W, height=H))
            ren.build(spec, assets)
            canvas[y0:y0 + H, x0:x0 + W] = ren.render_view(spec["views"][0])["rgb"]
        p = out / ("fruit_before.png" if before else "fruit_after.png")
        iio.imwrite(p, canvas)
        print("wrote", p, p.stat().st_size, "bytes")
    materials.peel = new_peel


if __name__ == "__main__":
    main()
