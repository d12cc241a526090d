"""Before/after pictures of the camera effects for docs/realism.md (needs hwangmod[render]).

Run: .venv/bin/python docs/realism_effects.py   (about a minute on 2 cores)

Renders frames 0 and 2 of scene 0 of a canopy-preset approach sequence (Cycles, 320x240, 16 spp, pixel
filter 1.5 px) once, then writes under docs/images/realism/:

* ``effects_before.png`` / ``effects_after.png``: frame 0 as rendered, and with sensor noise (1,500 e-
  full well, 6 e- read noise), -0.5 EV exposure, white balance R x1.10 / B x0.90, 30 % corner vignetting
  and JPEG quality 70 (encoded and decoded again);
* ``effects_dof_before.png`` / ``effects_dof_after.png``: a 2x close-up crop of frame 2 without and with
  depth of field; the D435 colour camera's own defocus (f 1.88 mm, f/2) is at most ~2 px, so this uses a
  longer lens (f 6 mm, f/1.4, focused on the nearest fruit) to make the layered blur visible;
* ``effects_motion_before.png`` / ``effects_motion_after.png``: frame 2 without and with motion blur
  along the trajectory (shutter 0.5 of the frame interval; the camera moves 75 mm per frame).
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
OUT = REPO / "docs" / "images" / "realism"

JOB = """[job]
scenes = 1
views = 5
seed = 3
scene = "{repo}/scenes/canopy.toml"
models = "{repo}/meshes/models"
occluders = "{repo}/meshes/occluders"
output = "{tmp}/out"
[render]
width = 320
height = 240
samples = 16
filter_width = 1.5
threads = 2
[sequence]
enabled = true
start_mm = 650.0
end_mm = 350.0
"""


def _save(name: str, rgb: np.ndarray) -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(OUT / name), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_PNG_COMPRESSION, 9])
    print(f"{OUT / name}: {(OUT / name).stat().st_size // 1024} KB")


def _jpeg(rgb: np.ndarray, quality: int) -> np.ndarray:
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, quality])
    return cv2.cvtColor(cv2.imdecode(buf, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)


def _crop2x(rgb: np.ndarray, cy: int, cx: int) -> np.ndarray:
    h, w = rgb.shape[0] // 2, rgb.shape[1] // 2
    y0, x0 = int(np.clip(cy - h // 2, 0, rgb.shape[0] - h)), int(np.clip(cx - w // 2, 0, rgb.shape[1] - w))
    return cv2.resize(rgb[y0:y0 + h, x0:x0 + w], (2 * w, 2 * h), interpolation=cv2.INTER_NEAREST)


def main() -> None:
    from hwangmod.sensor import effects as fx
    from hwangmod.farm.job import load_job
    from hwangmod.farm.runner import job_obj_ids
    from hwangmod.render.blender import BlenderRenderer
    from hwangmod.render.exr import linear_to_srgb8
    from hwangmod.scene.assets import load_assets
    from hwangmod.scene.sampler import sample_scene

    with tempfile.TemporaryDirectory() as tmp:
        (Path(tmp) / "job.toml").write_text(JOB.format(repo=REPO, tmp=tmp))
        spec = load_job(Path(tmp) / "job.toml")
        j = spec.job
        assets = load_assets(j["models"], j["occluders"], job_obj_ids(spec), j["models_eval"], spec.path)
        scene = sample_scene(spec.preset, spec.sampling(), assets, 0)
        r = BlenderRenderer(spec.render)
        r.build(scene, assets)
        p0, p2 = r.render_view(scene["views"][0]), r.render_view(scene["views"][2])
    K = scene["image"]["K"]
    look = {"exposure_ev": -0.5, "wb_gains": [1.1, 1.0, 0.9], "vignetting_corner": 0.3, "full_well_e": 1500.0,
            "read_noise_e": 6.0, "noise_seed": 1}
    _save("effects_before.png", p0["rgb"])
    _save("effects_after.png", _jpeg(linear_to_srgb8(fx.apply_effects(p0["rgb_linear"], p0["depth_mm"], look, K)), 70))

    fruit = (p2["index"] >= 1) & (p2["index"] < 999)
    z = np.where(fruit, p2["depth_mm"], np.inf)
    cy, cx = np.unravel_index(np.argmin(z), z.shape)
    dof = {"dof": {"focal_length_mm": 6.0, "f_number": 1.4, "focus_mm": float(z[cy, cx])}}
    _save("effects_dof_before.png", _crop2x(p2["rgb"], cy, cx))
    _save("effects_dof_after.png", _crop2x(linear_to_srgb8(fx.apply_effects(p2["rgb_linear"], p2["depth_mm"], dof, K)),
                                           cy, cx))
    motion = fx.frame_motion(scene["views"], 2)
    _save("effects_motion_before.png", p2["rgb"])
    _save("effects_motion_after.png", linear_to_srgb8(fx.apply_effects(p2["rgb_linear"], p2["depth_mm"],
                                                                       {"shutter": 0.5}, K, motion)))


if __name__ == "__main__":
    main()
