"""hwangmod against BlenderProc on one machine (issue 31 item 2): images/hour, CPU seconds and peak memory.

The job (issue 31): hwangmod's two fruit models (meshes/models), 10 fruit in the volume layout without leaves
or branches, 640x480, no denoiser, adaptive threshold 0.01, 3 light bounces, ``--scenes`` x ``--views``
images, the whole process timed from outside (process start, imports, scene building, render, writing).

* **hwangmod**: ``render_job`` on that job (RGB filter 0.01 px, so no separate label render), BOP output
  (rgb JPEG, depth, mask, mask_visib, scene_gt/_info/_coco, camera).
* **BlenderProc** (GitHub main, external-bpy mode: ``USE_EXTERNAL_BPY_MODULE=1`` with ``bpy==4.2.0``, in its
  own venv): its BOP-challenge recipe with the same models (``load_bop_objs``; the folder is named ``icbin``
  because the bop_toolkit's table knows only its own datasets, and icbin's object ids are exactly 1 and 2),
  10 of a pool of 20 instances per scene at uniform rotations in a 30 cm cube (``sample_poses``, collision
  checked), its room of five planes (a noise-textured material: no CC textures here) with an emissive
  ceiling and a point light, cameras on a 0.2-0.7 m shell (-25..60 deg elevation) looking at the fruit, the
  D435 intrinsics, depth without antialiasing, ``write_bop`` (JPEG, depth scale 0.1) and, where the
  bop_toolkit's pyrender path works, its masks/gt_info/coco (``calc_mask_info_coco``).

Rows: ``--samples`` (16 and 64 spp) and **equal quality**: each tool at the cheapest sample count whose worst
fruit-pixel PSNR reaches 35 dB against its own 1,024-spp reference (bench/quality.py's rule: reference
adaptive off, 8 bounces, another Cycles seed; 8-bit sRGB; fruit pixels from the tool's own instance pass),
searched over ``--grid`` on ``--quality-views`` views at ``--quality-width`` x ``--quality-height``.
``--runs`` fresh processes per tool and row, alternating which tool goes first. Per row: images/hour
(min / median / max), CPU seconds per image (user + system of the process tree, from ``wait4``: robust on a
shared machine) and its ratio, peak resident memory. Results: bench/results/peers.json.

Absent BlenderProc (``--peers`` folder, default /work/peers or $HWANGMOD_PEERS, holding ``BlenderProc/`` and
``venv/``), the bench prints one line saying why and exits 0: nothing of it is needed by the project or CI.
Run: .venv/bin/python bench/peers.py [--runs 3] [--samples 16,64] [--scenes 4] [--views 2] [--no-equal-quality]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from _common import machine, report, run_measured  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
TAG = "BENCH_JSON "
K = [[615.0, 0.0, 319.5], [0.0, 615.0, 239.5], [0.0, 0.0, 1.0]]  # the job's D435 intrinsics at 640x480
MIN_PSNR = 35.0


def peer_python(peers: Path) -> tuple[Path | None, str]:
    """The peer venv's python that imports BlenderProc in external-bpy mode, or (None, why not)."""
    bp, py = peers / "BlenderProc", peers / "venv" / "bin" / "python"
    if not (bp / "blenderproc" / "__init__.py").is_file():
        return None, f"no BlenderProc checkout at {bp}"
    if not py.exists():
        return None, f"no peer venv at {peers / 'venv'} (python -m venv it, then pip install bpy==4.2.0 -e {bp})"
    # os._exit: bpy 4.2 as a module may crash while the interpreter tears down (after the answer is out)
    code = "import os, sys, blenderproc, bpy; print('bpy', bpy.app.version_string); sys.stdout.flush(); os._exit(0)"
    try:
        p = subprocess.run([str(py), "-c", code], capture_output=True, text=True, timeout=300, cwd=peers,
                           env=dict(os.environ, USE_EXTERNAL_BPY_MODULE="1", PYTHONPATH=str(bp)))
    except (OSError, subprocess.TimeoutExpired) as exc:
        return None, f"{py} cannot run ({exc})"
    if p.returncode != 0:
        last = (p.stderr.strip().splitlines() or [f"exit code {p.returncode}"])[-1]
        return None, f"BlenderProc does not import in {peers / 'venv'}: {last}"
    version = p.stdout.split("bpy ", 1)[-1].strip()
    if not version.startswith("4.2"):
        return None, f"the peer venv's bpy is {version!r}, BlenderProc main wants 4.2 (pip install bpy==4.2.0)"
    return py, ""


# ---------------------------------------------------------------- hwangmod side (this venv)
HWANGMOD = r"""
import json, sys
from hwangmod.farm.runner import render_job
s = render_job(sys.argv[1], out=sys.argv[2], progress=False)
print("BENCH_JSON " + json.dumps({"images": s.images, "stages": dict(s.stages)}))
"""

HW_QUALITY = r"""
import json, sys, time
from pathlib import Path
from hwangmod.bop.layout import DatasetLayout
from hwangmod.farm.job import load_job
from hwangmod.farm.runner import job_obj_ids, render_job
from hwangmod.render.blender import BlenderRenderer
from hwangmod.render.quality import fruit_mask, psnr
from hwangmod.scene.assets import load_assets
from hwangmod.scene.spec import load_spec
a = json.loads(sys.argv[1])
render_job(a["job"], out=a["data"], progress=False, scenes=1)   # the scene spec (and labels) of scene 0
job = load_job(a["job"]); j = job.job
spec = load_spec(DatasetLayout(a["data"]).scene(j["split"], 0).scene_spec)
assets = load_assets(j["models"], j["occluders"], job_obj_ids(job), j["models_eval"], job.path)
def render(view, samples, adaptive, bounces, seed):
    r = BlenderRenderer(dict(job.render, samples=samples, adaptive_threshold=adaptive, light_bounces=bounces))
    r.build(spec, assets)
    t = time.process_time()
    p = r.render_view(dict(view, cycles_seed=seed))
    return p["rgb"], p["index"], time.process_time() - t
out = []
for view in spec["views"][: a["views"]]:
    ref, index, _ = render(view, a["ref_spp"], 0.0, 8, int(view["cycles_seed"]) + 1)
    mask = fruit_mask(index)
    for spp in a["grid"]:
        img, _, cpu = render(view, spp, a["adaptive"], a["bounces"], int(view["cycles_seed"]))
        out.append({"spp": spp, "psnr_fruit": psnr(img, ref, mask), "cpu_s": cpu})
print("BENCH_JSON " + json.dumps(out))
"""


def hw_job(d: Path, a, samples: int, scenes: int, views: int, width=640, height=480) -> Path:
    """The issue's job for hwangmod: a volume preset with 10 fruit, no leaves, no branches."""
    from hwangmod.farm.job import job_toml

    text = (REPO / "scenes" / "volume.toml").read_text()
    text = text.replace("count = [6, 12]", "count = 10").replace("count = [12, 24]", "count = 0")
    text = text.replace("count = [0, 2]", "count = 0")
    assert text.count("count = 10") == 1 and text.count("count = 0\n") == 2, "scenes/volume.toml changed its counts"
    (d / "peer_scene.toml").write_text(text)
    path = d / f"hw_{samples}_{width}.toml"
    path.write_text(job_toml(
        job={"scenes": scenes, "views": views, "seed": a.seed, "scene": d / "peer_scene.toml", "output": d / "out",
             "models": REPO / "meshes/models", "occluders": REPO / "meshes/occluders"},
        render={"width": width, "height": height, "samples": samples, "adaptive_threshold": a.adaptive,
                "denoiser": "none", "light_bounces": a.bounces, "filter_width": 0.01}))
    return path


# ---------------------------------------------------------------- BlenderProc side (the peer venv)
BLENDERPROC = r'''
import blenderproc as bproc  # first, as BlenderProc requires
import json, os, sys, time
import numpy as np
import bpy
a = json.loads(sys.argv[1])
stages = {"init+load": 0.0, "sample": 0.0, "render": 0.0, "write": 0.0}
t = time.perf_counter()
np.random.seed(a["seed"])
bproc.init()
pool = bproc.loader.load_bop_objs(bop_dataset_path=a["bop"], obj_ids=[1, 2], sample_objects=True,
                                  num_of_objs_to_sample=2 * a["fruit"], object_model_unit="mm")
for o in pool:
    o.set_shading_mode("auto")
    o.hide(True)
room = [bproc.object.create_primitive("PLANE", scale=[2, 2, 1]),
        bproc.object.create_primitive("PLANE", scale=[2, 2, 1], location=[0, -2, 2], rotation=[-1.570796, 0, 0]),
        bproc.object.create_primitive("PLANE", scale=[2, 2, 1], location=[0, 2, 2], rotation=[1.570796, 0, 0]),
        bproc.object.create_primitive("PLANE", scale=[2, 2, 1], location=[2, 0, 2], rotation=[0, -1.570796, 0]),
        bproc.object.create_primitive("PLANE", scale=[2, 2, 1], location=[-2, 0, 2], rotation=[0, 1.570796, 0])]
room_mat = bproc.material.create("room")
nt = room_mat.blender_obj.node_tree
noise = nt.nodes.new("ShaderNodeTexNoise")
ramp = nt.nodes.new("ShaderNodeValToRGB")
nt.links.new(noise.outputs["Fac"], ramp.inputs["Fac"])
nt.links.new(ramp.outputs["Color"], nt.nodes["Principled BSDF"].inputs["Base Color"])
for p in room:
    p.replace_materials(room_mat)
light_plane = bproc.object.create_primitive("PLANE", scale=[3, 3, 1], location=[0, 0, 10])
light_mat = bproc.material.create("light_material")
light_point = bproc.types.Light()
light_point.set_energy(200)
bproc.camera.set_intrinsics_from_K_matrix(np.array(a["K"]), a["width"], a["height"])
bproc.renderer.set_max_amount_of_samples(a["samples"])
bproc.renderer.set_noise_threshold(a["adaptive"])
bproc.renderer.set_denoiser(None)
bproc.renderer.set_light_bounces(diffuse_bounces=a["bounces"], glossy_bounces=a["bounces"], max_bounces=a["bounces"],
                                 transmission_bounces=a["bounces"], transparent_max_bounces=a["bounces"])
bproc.renderer.enable_depth_output(activate_antialiasing=False)
if a["quality"]:
    bproc.renderer.enable_segmentation_output(map_by=["category_id"], default_values={"category_id": 0})
stages["init+load"] += time.perf_counter() - t
centre = np.array([0.0, 0.0, 0.5])
def place(obj):
    obj.set_location(np.random.uniform(centre - 0.15, centre + 0.15))
    obj.set_rotation_euler(bproc.sampler.uniformSO3())
n, quality = 0, []
for scene in range(a["scenes"]):
    t = time.perf_counter()
    fruit = list(np.random.choice(pool, size=a["fruit"], replace=False))
    for o in fruit:
        o.hide(False)
        o.get_materials()[0].set_principled_shader_value("Roughness", np.random.uniform(0.3, 0.7))
    room_mat.blender_obj.node_tree.nodes["Principled BSDF"].inputs["Roughness"].default_value = np.random.uniform(0.5, 1)
    noise.inputs["Scale"].default_value = np.random.uniform(2, 20)
    ramp.color_ramp.elements[0].color = (*np.random.uniform(0.05, 0.3, 3), 1)
    ramp.color_ramp.elements[1].color = (*np.random.uniform(0.2, 0.6, 3), 1)
    light_mat.make_emissive(emission_strength=np.random.uniform(3, 6),
                            emission_color=np.random.uniform([0.5, 0.5, 0.5, 1.0], [1.0, 1.0, 1.0, 1.0]))
    light_plane.replace_materials(light_mat)
    light_point.set_color(np.random.uniform([0.5, 0.5, 0.5], [1, 1, 1]))
    light_point.set_location(bproc.sampler.shell(center=[0, 0, 0], radius_min=1, radius_max=1.5,
                                                 elevation_min=5, elevation_max=89))
    bproc.object.sample_poses(objects_to_sample=fruit, sample_pose_func=place, max_tries=1000)
    for v in range(a["views"]):
        loc = bproc.sampler.shell(center=centre, radius_min=0.2, radius_max=0.7, elevation_min=-25, elevation_max=60)
        R = bproc.camera.rotation_from_forward_vec(bproc.object.compute_poi(fruit) - loc,
                                                   inplane_rot=np.random.uniform(-0.7854, 0.7854))
        bproc.camera.add_camera_pose(bproc.math.build_transformation_mat(loc, R), frame=v)
    stages["sample"] += time.perf_counter() - t
    if a["quality"]:  # one render per grid setting and the reference, RGB and fruit pixels only
        sc = bpy.context.scene
        def rgb(spp, adaptive, bounces, seed):
            bproc.renderer.set_max_amount_of_samples(spp)
            bproc.renderer.set_noise_threshold(adaptive)
            bproc.renderer.set_light_bounces(diffuse_bounces=bounces, glossy_bounces=bounces, max_bounces=bounces,
                                             transmission_bounces=bounces, transparent_max_bounces=bounces)
            sc.cycles.seed = seed
            t = time.process_time()
            d = bproc.renderer.render()
            return d, time.process_time() - t
        ref, _ = rgb(a["ref_spp"], 0.0, 8, 1)
        for spp in a["grid"]:
            d, cpu = rgb(spp, a["adaptive"], a["bounces"], 0)
            for v in range(a["views"]):
                np.save(f"{a['out']}/ref_{v}.npy", ref["colors"][v]); np.save(f"{a['out']}/mask_{v}.npy", ref["category_id_segmaps"][v] > 0)
                np.save(f"{a['out']}/img_{spp}_{v}.npy", d["colors"][v])
            quality.append({"spp": spp, "cpu_s": cpu / a["views"]})
        break
    t = time.perf_counter()
    data = bproc.renderer.render()
    stages["render"] += time.perf_counter() - t
    t = time.perf_counter()
    bproc.writer.write_bop(os.path.join(a["out"], "bop_data"), target_objects=fruit, depths=data["depth"],
                           colors=data["colors"], color_file_format="JPEG", depth_scale=0.1,
                           calc_mask_info_coco=a["masks"], ignore_dist_thres=10)
    stages["write"] += time.perf_counter() - t
    n += len(data["colors"])
    for o in fruit:
        o.hide(True)
    bproc.utility.reset_keyframes()
print("BENCH_JSON " + json.dumps({"images": n, "stages": stages, "quality": quality}))
'''


def bp_args(d: Path, a, samples: int, scenes: int, views: int, out: Path, width=640, height=480,
            quality=False) -> str:
    """The BlenderProc script's arguments (JSON); the models folder (named icbin, see above) is made once."""
    bop = d / "bop" / "icbin"
    if not bop.exists():
        (bop / "models").mkdir(parents=True)
        for f in (REPO / "meshes/models").iterdir():
            (bop / "models" / f.name).symlink_to(f)
    out.mkdir(parents=True, exist_ok=True)
    scale = width / 640.0
    k = [[K[0][0] * scale, 0, (K[0][2] + 0.5) * scale - 0.5], [0, K[1][1] * scale, (K[1][2] + 0.5) * scale - 0.5],
         [0, 0, 1]]
    return json.dumps({"bop": str(bop), "seed": a.seed, "fruit": 10, "K": k, "width": width, "height": height,
                       "samples": samples, "adaptive": a.adaptive, "bounces": a.bounces, "scenes": scenes,
                       "views": views, "out": str(out), "masks": a.masks, "quality": quality,
                       "grid": a.grid, "ref_spp": a.ref_spp})


def _record(r: dict, what: str):
    """The process's BENCH_JSON record. BlenderProc's process (bpy 4.2 with pyrender's EGL context) may die
    at interpreter exit (SIGSEGV) after printing its record: that counts as finished, the exit is noted."""
    lines = [ln for ln in r["stdout"].splitlines() if ln.startswith(TAG)]
    if not lines or (r["rc"] != 0 and what.startswith("hwangmod")):
        sys.exit(f"bench/peers.py: the {what} process failed (exit {r['rc']}):\n{r['stderr'][-3000:]}")
    rec = json.loads(lines[-1][len(TAG):])
    if isinstance(rec, dict):
        rec["exit_code"] = r["rc"]
    return rec


class Sides:
    """Runs one hwangmod or BlenderProc process of a row (fresh process, measured from outside)."""

    def __init__(self, d: Path, a, py: Path):
        self.d, self.a, self.py = d, a, py
        self.bp_env = dict(os.environ, USE_EXTERNAL_BPY_MODULE="1", PYTHONPATH=str(a.peers / "BlenderProc"))
        (d / "bp.py").write_text(BLENDERPROC)
        self.k = 0

    def run(self, side: str, samples: int, scenes: int, views: int) -> dict:
        self.k += 1
        out = self.d / f"{side}{self.k}"
        if side == "hwangmod":
            job = hw_job(self.d, self.a, samples, scenes, views)
            r = run_measured([sys.executable, "-c", HWANGMOD, job, out], cwd=REPO)
        else:
            r = run_measured([str(self.py), self.d / "bp.py", bp_args(self.d, self.a, samples, scenes, views, out)],
                             cwd=self.d, env=self.bp_env)
        rec = _record(r, side)
        return {**rec, "wall_s": r["wall_s"], "cpu_s": r["cpu_s"], "peak_rss_mb": r["peak_rss_mb"]}

    def quality(self, side: str) -> list[dict]:
        """[{spp, psnr_fruit (worst over the views), cpu_s per image}] of the grid against the 1,024-spp reference."""
        a, out = self.a, self.d / f"q_{side}"
        w, h, v = a.quality_width, a.quality_height, a.quality_views
        if side == "hwangmod":
            arg = json.dumps({"job": str(hw_job(self.d, a, 16, 1, v, w, h)), "data": str(out), "views": v,
                              "ref_spp": a.ref_spp, "grid": a.grid, "adaptive": a.adaptive, "bounces": a.bounces})
            rows = _record(run_measured([sys.executable, "-c", HW_QUALITY, arg], cwd=REPO), "hwangmod quality")
        else:
            rec = _record(run_measured([str(self.py), self.d / "bp.py", bp_args(self.d, a, 16, 1, v, out, w, h, True)],
                                       cwd=self.d, env=self.bp_env), "BlenderProc quality")
            import numpy as np

            from hwangmod.render.quality import psnr

            rows = []
            for q in rec["quality"]:
                for view in range(v):
                    def u8(x):
                        return np.asarray(x)[..., :3].astype(np.uint8)
                    img, ref = u8(np.load(out / f"img_{q['spp']}_{view}.npy")), u8(np.load(out / f"ref_{view}.npy"))
                    rows.append({"spp": q["spp"], "cpu_s": q["cpu_s"],
                                 "psnr_fruit": psnr(img, ref, np.load(out / f"mask_{view}.npy"))})
        worst: dict[int, dict] = {}
        for r in rows:
            w0 = worst.setdefault(r["spp"], {"spp": r["spp"], "psnr_fruit": r["psnr_fruit"], "cpu_s": []})
            w0["psnr_fruit"] = min(w0["psnr_fruit"], r["psnr_fruit"])
            w0["cpu_s"].append(r["cpu_s"])
        return [{**x, "cpu_s": statistics.median(x["cpu_s"])} for x in sorted(worst.values(), key=lambda x: x["spp"])]


def cheapest_spp(grid_rows: list[dict]) -> int | None:
    """bench/quality.py's rule (:func:`hwangmod.render.quality.cheapest`) on a sample-count grid, samples as
    the cost (the grid's one-shot timings are too noisy on a shared machine): the fewest samples whose worst
    fruit PSNR reaches 35 dB; None when none does."""
    from hwangmod.render.quality import cheapest

    row = cheapest(grid_rows, MIN_PSNR, cost="spp", quality="psnr_fruit", tolerance=0.0)
    return None if row is None else row["spp"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--peers", type=Path, default=Path(os.environ.get("HWANGMOD_PEERS", "/work/peers")))
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--samples", default="16,64")
    ap.add_argument("--scenes", type=int, default=4)
    ap.add_argument("--views", type=int, default=2)
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--adaptive", type=float, default=0.01)
    ap.add_argument("--bounces", type=int, default=3)
    ap.add_argument("--no-masks", dest="masks", action="store_false",
                    help="BlenderProc: write_bop without calc_mask_info_coco (when its pyrender path cannot run)")
    ap.add_argument("--no-equal-quality", dest="equal_quality", action="store_false")
    ap.add_argument("--grid", default="8,16,32,64,128")
    ap.add_argument("--ref-spp", type=int, default=1024)
    ap.add_argument("--quality-width", type=int, default=320)
    ap.add_argument("--quality-height", type=int, default=240)
    ap.add_argument("--quality-views", type=int, default=2)
    ap.add_argument("--bp-equal-spp", type=int, help="BlenderProc's equal-quality sample count from an earlier "
                    "search (its side of the job is unchanged; skips its 1,024-spp reference)")
    a = ap.parse_args()
    py, why = peer_python(a.peers)
    if py is None:
        print(f"bench/peers.py: skipped: {why}")
        return
    a.grid = [int(x) for x in a.grid.split(",")]
    rows, raw = [], {}
    with tempfile.TemporaryDirectory(prefix="hwangmod-peers-") as d:
        sides = Sides(Path(d), a, py)
        settings = [(f"{s} spp", {"hwangmod": s, "BlenderProc": s}) for s in map(int, a.samples.split(","))]
        if a.equal_quality:
            chosen = {}
            for side in ("hwangmod", "BlenderProc"):
                if side == "BlenderProc" and a.bp_equal_spp:
                    chosen[side] = a.bp_equal_spp
                    continue
                raw[f"quality {side}"] = q = sides.quality(side)
                chosen[side] = cheapest_spp(q)
                print(f"{side} quality grid (worst fruit PSNR dB by spp): "
                      + ", ".join(f"{x['spp']}: {x['psnr_fruit']:.1f}" for x in q), file=sys.stderr)
            if None in chosen.values():
                print(f"equal quality: no grid setting reaches {MIN_PSNR} dB for "
                      f"{[s for s, v in chosen.items() if v is None]}; row left out", file=sys.stderr)
            else:
                settings.append((f"equal quality ({MIN_PSNR:g} dB)", chosen))
        for label, spp in settings:
            runs = {"hwangmod": [], "BlenderProc": []}
            for r in range(a.runs):
                for side in (("hwangmod", "BlenderProc") if r % 2 == 0 else ("BlenderProc", "hwangmod")):
                    runs[side].append(sides.run(side, spp[side], a.scenes, a.views))
                    x = runs[side][-1]
                    print(f"{label} run {r + 1}/{a.runs} {side} ({spp[side]} spp): {x['images']} images, wall "
                          f"{x['wall_s']:.1f} s, CPU {x['cpu_s']:.1f} s, peak {x['peak_rss_mb']:.0f} MiB", file=sys.stderr)
            raw[label] = runs
            rows += _rows(label, spp, runs)
    report("peers", rows, meta={"machine": machine(), "args": {k: str(v) for k, v in vars(a).items()}, "raw": raw})


def _rows(label: str, spp: dict, runs: dict) -> list[dict]:
    def sp(v):
        return {"min": min(v), "median": statistics.median(v), "max": max(v)}

    out = []
    for side, xs in runs.items():
        iph = sp([3600 * x["images"] / x["wall_s"] for x in xs])
        cpu = sp([x["cpu_s"] / x["images"] for x in xs])
        out.append({"row": label, "side": side, "spp": spp[side], "runs": len(xs), "img/h min": iph["min"],
                    "img/h median": iph["median"], "img/h max": iph["max"], "CPU s/img median": cpu["median"],
                    "peak MiB max": max(x["peak_rss_mb"] for x in xs)})
    hw, bp = runs["hwangmod"], runs["BlenderProc"]
    ratio = sp([(b["cpu_s"] / b["images"]) / (h["cpu_s"] / h["images"]) for h, b in zip(hw, bp)])
    wall = sp([(b["wall_s"] / b["images"]) / (h["wall_s"] / h["images"]) for h, b in zip(hw, bp)])
    out.append({"row": label, "side": "BlenderProc / hwangmod", "spp": "", "runs": len(hw),
                "img/h min": wall["min"], "img/h median": wall["median"], "img/h max": wall["max"],
                "CPU s/img median": ratio["median"], "peak MiB max": f"CPU ratio {ratio['min']:.2f}-{ratio['max']:.2f}"})
    return out


if __name__ == "__main__":
    main()
