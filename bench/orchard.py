"""Benchmark: the orchard preset — tree generation, sampling, triangle counts, and (``--cycles``) Cycles time
per image of orchard vs volume.

Sampling (no bpy): ``--runs`` runs over scenes 0..``--scenes``-1 of a job on scenes/orchard.toml (640x480,
2 views), every generator cache cleared before each scene (cold, as in a fresh render process):
``sample`` is ``sample_scene`` itself (it builds the trees it needs, hangs fruit, tests collisions and the
views' visibility at 1/4 size), ``tree gen`` regenerates the scene's generated meshes from its spec (main
tree, 4 neighbours, ground). Figures are CPU seconds (``time.process_time``) per scene, the mean of a run's
scenes, min / median / max over the runs; fruit and triangle counts are min / median / max over the scenes.

Scene build (``--build``, bpy): one fresh process samples the same scenes, then times
``BlenderRenderer.build(spec, assets)`` (Blender meshes, materials, world, camera; no render) per scene in
CPU seconds, ``--runs`` runs, then each scene's first render at ``--width`` x ``--height`` with 1 spp
(Cycles' BVH build dominates it), and reports the process's peak resident memory. ``--instanced`` sets
``[tree] leaf_instances = true``, ``--leaf-density`` overrides ``[tree] leaf_density``.

Cycles (``--cycles``): one fresh process per preset runs ``render_job`` on ``--scenes`` scenes x ``--views``
views at ``--width`` x ``--height``, ``--samples`` spp (adaptive sampling off, no denoiser, 4 bounces),
and reports its stages per image: build, render, annotate+write.
Cost per image (``--cost``, issue 28 item 4): ``--runs`` fresh ``render_job`` processes per preset (``--preset``
and ``--baseline``), each rendering job scene ``--scene-index`` x 1 view at ``--width`` x ``--height`` (640x480)
at the preset's own [render] quality (the job sets no quality key), job seed 1. Per run: the process's CPU
seconds (user + system, wait4: robust to a shared machine), wall seconds, peak RSS (MiB), the load average
before, the pipeline's stages (CPU s: sample, build, render, annotate, write) and, inside the RGB render,
Cycles' phases from its ``render_stats`` messages (wall s: sync + BVH until the first sample, the samples +
OIDN, saving). ``--jobs N`` runs N processes side by side (on a busy machine: CPU seconds still count,
wall seconds then say little). ``--variant KEY=VALUE`` (repeatable, ``section.key``) overrides the preset's TOML.
Run: .venv/bin/python bench/orchard.py [--runs 3 --scenes 4] [--build] [--cycles --width 320 --height 240 --samples 32]
     .venv/bin/python bench/orchard.py --cost --width 640 --height 480 [--preset orchard --baseline orchard_young]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from _common import report, run_measured, spread  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))



def _job_text(preset, scenes, views, out, width, height, samples) -> str:
    from hwangmod.farm.job import job_toml

    return job_toml(
        job={"name": f"bench-{preset}", "scenes": scenes, "views": views, "seed": 1,
             "scene": f"{REPO}/scenes/{preset}.toml", "output": out, "models": REPO / "meshes" / "models",
             "occluders": REPO / "meshes" / "occluders"},
        render={"width": width, "height": height, "samples": samples, "adaptive_threshold": 0.0,
                "denoiser": "none", "light_bounces": 4})

RUN = r"""
import json, sys
from hwangmod.farm.runner import render_job
s = render_job(sys.argv[1], progress=False)
print("BENCH_JSON " + json.dumps({"images": s.images, "stages": dict(s.stages)}))
"""


def _clear_caches():
    from hwangmod.scene.assets import clear_generator_caches

    clear_generator_caches()


BUILD = r"""
import json, resource, sys, time
from hwangmod.farm.job import load_job
from hwangmod.render import create_engine
from hwangmod.scene.assets import load_assets
from hwangmod.scene.sampler import sample_scene
job = load_job(sys.argv[1])
j = job.job
assets = load_assets(j["models"], j["occluders"], [1, 2], j["models_eval"])
specs = [sample_scene(job.preset, job.sampling(), assets, k) for k in range(int(sys.argv[2]))]
eng = create_engine(job.render)
runs, render = [], []
for r in range(int(sys.argv[3])):
    t = time.process_time()
    for s in specs:
        eng.build(s, assets)
    runs.append((time.process_time() - t) / len(specs))
for s in specs:  # the first render of a built scene: Cycles' BVH build + the samples
    eng.build(s, assets)
    t = time.process_time()
    eng.render_view(s["views"][0])
    render.append(time.process_time() - t)
eng.close()
leaves = sum(len(assets.occluder_shape(o).mesh.faces) for s in specs for o in s["occluders"] if o["kind"].endswith("_leaves"))
print("BENCH_JSON " + json.dumps({"runs": runs, "render": render, "leaf_tris_per_scene": leaves / len(specs),
                                  "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""


def _job(tmp: Path, args, preset="orchard", views=2, width=640, height=480, samples=1) -> Path:
    p = tmp / f"{preset}.toml"
    p.write_text(_job_text(preset, args.scenes, views, tmp / preset, width, height, samples))
    if preset == "orchard" and args.preset != "orchard":
        p.write_text(p.read_text().replace(f"{REPO}/scenes/orchard.toml", f"{REPO}/scenes/{args.preset}.toml"))
    if preset == "orchard" and (args.leaf_density or args.instanced):  # a variant of the preset
        text = (REPO / "scenes" / f"{args.preset}.toml").read_text()
        if args.leaf_density:
            line = next(x for x in text.splitlines() if x.startswith("leaf_density ="))
            text = text.replace(line, f"leaf_density = {args.leaf_density}")
        if args.instanced:
            text = text.replace("[tree]\n", "[tree]\nleaf_instances = true\n")
        (tmp / "orchard_variant.toml").write_text(text)
        p.write_text(p.read_text().replace(f"{REPO}/scenes/{args.preset}.toml", str(tmp / "orchard_variant.toml")))
    return p


def _row(what, values, fmt=".3f") -> dict:
    return {"what": what, **{k: f"{v:{fmt}}" if k != "runs" else v for k, v in spread(values).items()}}


def _visible_fruit_per_view(spec, inputs, assets) -> list[int]:
    """Per view: how many fruit show at least the preset's ``camera.min_visible_px`` (40) pixels, counted as
    the sampler's view check does (rasterised at 1/4 size, x 16)."""
    from hwangmod.core.raster import rasterize
    from hwangmod.scene.spec import posed_meshes
    from hwangmod.scene.views import VISIBILITY_DOWNSCALE, small_camera

    K, w, h = small_camera(inputs)
    out = []
    for v in spec["views"]:
        meshes, ids = posed_meshes(spec["fruits"], spec["occluders"], assets, v["R_w2c"], v["t_w2c"])
        _, idx = rasterize(K, w, h, meshes, ids)
        n = len(spec["fruits"])
        px = np.bincount(idx.ravel(), minlength=n + 1)[1 : n + 1] * VISIBILITY_DOWNSCALE**2
        out.append(int((px >= 40).sum()))
    return out


def sampling(args, tmp: Path) -> list[dict]:
    from hwangmod.farm.job import load_job
    from hwangmod.scene.assets import load_assets
    from hwangmod.scene.sampler import sample_scene

    job = load_job(_job(tmp, args))
    j = job.job
    assets = load_assets(j["models"], j["occluders"], [1, 2], j["models_eval"])
    gen_runs, samp_runs, tris, fruit, visible = [], [], {}, [], []
    for r in range(args.runs):
        gen_s, samp_s = [], []
        for k in range(args.scenes):
            _clear_caches()
            t = time.process_time()
            spec = sample_scene(job.preset, job.sampling(), assets, k)
            samp_s.append(time.process_time() - t)
            _clear_caches()
            t = time.process_time()
            shapes = [assets.occluder_shape(o) for o in spec["occluders"]]
            gen_s.append(time.process_time() - t)
            if r == 0:
                visible += _visible_fruit_per_view(spec, job.sampling(), assets)
                for o, s in zip(spec["occluders"], shapes):
                    tris.setdefault(o["kind"], []).append(len(s.mesh.faces))
                tris.setdefault("total", []).append(sum(len(s.mesh.faces) for s in shapes))
                fruit.append(len(spec["fruits"]))
        samp_runs.append(sum(samp_s) / len(samp_s))
        gen_runs.append(sum(gen_s) / len(gen_s))
    rows = [_row("sample CPU s/scene (over runs)", samp_runs), _row("tree gen CPU s/scene (over runs)", gen_runs),
            _row("fruit/scene (over scenes)", fruit, ".0f"),
            _row("fruit visible in a view, >= min_visible_px (over views)", visible, ".0f")]
    rows += [_row(f"triangles {kind} (over occluders x scenes)", v, ".0f") for kind, v in tris.items()]
    return rows


def build(args, tmp: Path) -> list[dict]:
    job = _job(tmp, args, width=args.width, height=args.height)
    out = subprocess.run([sys.executable, "-c", BUILD, str(job), str(args.scenes), str(args.runs)],
                         cwd=REPO, capture_output=True, text=True, check=True)
    doc = json.loads(next(x for x in out.stdout.splitlines() if x.startswith("BENCH_JSON "))[11:])
    return [_row("Cycles scene build CPU s/scene (over runs)", doc["runs"]),
            _row(f"first render CPU s (BVH + 1 spp, {args.width}x{args.height}; over scenes)", doc["render"]),
            {"what": "leaf triangles per scene", "runs": 1, "min": f"{doc['leaf_tris_per_scene']:.0f}"},
            {"what": "process peak RSS MB", "runs": 1, "min": f"{doc['peak_rss_mb']:.0f}"}]


def cycles(args, tmp: Path) -> list[dict]:
    rows = []
    for preset in ("volume", "orchard"):
        p = _job(tmp, args, preset, args.views, args.width, args.height, args.samples)
        t = time.perf_counter()
        out = subprocess.run([sys.executable, "-c", RUN, str(p)], cwd=REPO, capture_output=True, text=True, check=True)
        wall = time.perf_counter() - t
        doc = json.loads(next(x for x in out.stdout.splitlines() if x.startswith("BENCH_JSON "))[11:])
        n = doc["images"]
        st = doc["stages"]
        rows.append({"preset": preset, "images": n, "size": f"{args.width}x{args.height}", "spp": args.samples,
                     "sample s/scene": f"{st['sample'] / args.scenes:.2f}", "build s/scene": f"{st['build'] / args.scenes:.2f}",
                     "render s/image": f"{st['render'] / n:.2f}", "annotate+write s/image": f"{(st['annotate'] + st['write']) / n:.3f}",
                     "process wall s": f"{wall:.1f}"})
    v, o = (float(r["render s/image"]) for r in rows)
    rows.append({"preset": "orchard / volume", "render s/image": f"{o / v:.2f}"})
    return rows


COST = r"""
import json, os, sys, time
import bpy
from hwangmod.farm.runner import render_job
log, keep = [], bpy.app.handlers.persistent  # persistent: the engine's factory reset keeps them
bpy.app.handlers.render_stats.append(keep(lambda text, *a: log.append((time.perf_counter(), text))))
bpy.app.handlers.render_pre.append(keep(lambda *a: log.append((time.perf_counter(), "render_pre"))))
bpy.app.handlers.render_post.append(keep(lambda *a: log.append((time.perf_counter(), "render_post"))))
s = render_job(sys.argv[1], progress=False, scene_indices=[int(sys.argv[2])])
print("BENCH_JSON " + json.dumps({"images": s.images, "stages": dict(s.stages), "stages_cpu": dict(s.stages_cpu),
                                  "log": log, "device": s.device, "failed": s.scenes_failed}))
"""


def _phases(log) -> dict:
    """Wall seconds of the RGB render's phases from its render_stats log: ``sync+bvh`` (render_pre to the
    first "Sample 0/N"), ``samples+denoise`` (to "Finished"), ``save`` (to render_post)."""
    renders, cur = [], None
    for t, text in log:
        if text == "render_pre":
            cur = {"pre": t}
            renders.append(cur)
        elif cur is not None and "Sample 0/" in text and "s0" not in cur:
            cur["s0"] = t
        elif cur is not None and text.endswith("Finished"):
            cur["fin"] = t
        elif cur is not None and text == "render_post":
            cur["post"] = t
    r = max(renders, key=lambda c: c.get("post", 0) - c["pre"])  # the RGB render (the label render: 1 spp)
    return {"sync+bvh": r["s0"] - r["pre"], "samples+denoise": r["fin"] - r["s0"], "save": r["post"] - r["fin"]}


def _preset_variant(name: str, tmp: Path, variants) -> Path:
    """scenes/<name>.toml with ``section.key=value`` overrides, written into ``tmp`` (or the file itself)."""
    path = REPO / "scenes" / f"{name}.toml"
    if not variants:
        return path
    lines = path.read_text().splitlines()
    for v in variants:
        dotted, value = v.split("=", 1)
        section, key = dotted.rsplit(".", 1)
        head = lines.index(f"[{section}]")
        end = next((i for i in range(head + 1, len(lines)) if lines[i].startswith("[")), len(lines))
        at = next((i for i in range(head + 1, end) if lines[i].split("=")[0].strip() == key), None)
        if at is None:
            lines.insert(head + 1, f"{key} = {value}")
        else:
            lines[at] = f"{key} = {value}"
    out = tmp / f"{name}_variant.toml"
    out.write_text("\n".join(lines) + "\n")
    return out


def _cost_rows(preset: str, runs: list[dict]) -> list[dict]:
    """The --cost table's rows of one preset from its runs (``cost``'s per-run dicts)."""
    rows = []
    rows.append(_row(f"{preset}: process CPU s", [x["cpu_s"] for x in runs], ".1f"))
    rows.append(_row(f"{preset}: process wall s", [x["wall_s"] for x in runs], ".1f"))
    rows.append(_row(f"{preset}: peak RSS MiB", [x["peak_rss_mb"] for x in runs], ".0f"))
    rows.append(_row(f"{preset}: load average (1 min) before", [x["load1_before"] for x in runs], ".2f"))
    for st in ("sample", "build", "render", "annotate", "write"):
        rows.append(_row(f"{preset}: stage {st} CPU s", [x["stages_cpu"].get(st, 0.0) for x in runs], ".2f"))
    for ph in ("sync+bvh", "samples+denoise", "save"):
        rows.append(_row(f"{preset}: RGB render {ph} wall s", [x["phases_wall"][ph] for x in runs], ".2f"))
    return rows


def cost(args, tmp: Path) -> tuple[list[dict], dict]:
    """--cost: per preset, ``--runs`` fresh processes rendering one view at the preset's own quality."""
    import os

    from hwangmod.farm.job import job_toml

    presets = [args.preset] + ([args.baseline] if args.baseline else [])

    def one(preset: str, r: int) -> dict:
        scene = _preset_variant(preset, tmp, args.variant if preset == args.preset else [])
        job = tmp / f"cost-{preset}-{r}.toml"
        job.write_text(job_toml(
            job={"name": f"cost-{preset}", "scenes": args.scene_index + 1, "views": 1, "seed": 1, "scene": scene,
                 "output": tmp / f"out-{preset}-{r}", "models": REPO / "meshes" / "models",
                 "occluders": REPO / "meshes" / "occluders"},
            render={"width": args.width, "height": args.height}))
        load = os.getloadavg()[0]
        m = run_measured([sys.executable, "-c", COST, job, args.scene_index], cwd=REPO)
        if m["rc"] != 0:
            raise SystemExit(f"{preset}: render failed: {m['stderr'][-2000:]}")
        doc = json.loads(next(x for x in m["stdout"].splitlines() if x.startswith("BENCH_JSON "))[11:])
        if doc["failed"] or not doc["images"]:
            why = [f.read_text() for f in (tmp / f"out-{preset}-{r}").rglob("failed/*.json")]
            raise SystemExit(f"{preset}: the scene failed: {why}")
        run = {"cpu_s": m["cpu_s"], "wall_s": m["wall_s"], "peak_rss_mb": m["peak_rss_mb"], "load1_before": load,
               "stages_cpu": doc["stages_cpu"], "stages_wall": doc["stages"], "phases_wall": _phases(doc["log"])}
        print(preset, r, json.dumps(run), flush=True)
        return run

    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(args.jobs) as pool:  # --jobs > 1: runs side by side (wall s then mean little)
        futures = {p: [pool.submit(one, p, r) for r in range(args.runs)] for p in presets}
    rows, raw = [], {}
    for preset in presets:
        runs = [f.result() for f in futures[preset]]
        raw[preset] = runs
        rows += _cost_rows(preset, runs)
    return rows, raw


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenes", type=int, default=4)
    ap.add_argument("--runs", type=int, default=3, help="sampling / build: timed runs over the scenes")
    ap.add_argument("--build", action="store_true", help="time Cycles' scene build (bpy) instead of sampling")
    ap.add_argument("--instanced", action="store_true", help="the preset with [tree] leaf_instances = true")
    ap.add_argument("--leaf-density", type=float, default=0.0, help="override [tree] leaf_density")
    ap.add_argument("--preset", default="orchard", help="a scenes/*.toml orchard preset, e.g. orchard_hedgerow")
    ap.add_argument("--views", type=int, default=2)
    ap.add_argument("--cycles", action="store_true")
    ap.add_argument("--cost", action="store_true", help="one view per process at the preset's own quality")
    ap.add_argument("--baseline", default=None, help="--cost: a second preset (default: the sapling orchard)")
    ap.add_argument("--scene-index", type=int, default=0, help="--cost: the job scene rendered")
    ap.add_argument("--variant", action="append", default=[], help="--cost: section.key=value for --preset")
    ap.add_argument("--tag", default="", help="--cost: suffix of the results file")
    ap.add_argument("--jobs", type=int, default=1, help="--cost: render processes at a time")
    ap.add_argument("--width", type=int, default=320)
    ap.add_argument("--height", type=int, default=240)
    ap.add_argument("--samples", type=int, default=32)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        if args.cost:
            if args.baseline is None:
                args.baseline = "orchard_young" if (REPO / "scenes" / "orchard_young.toml").exists() else "orchard"
                args.baseline = None if args.baseline == args.preset else args.baseline
            rows, raw = cost(args, Path(d))
            report(f"{args.preset}_cost_{args.width}x{args.height}{args.tag}", rows, {**vars(args), "raw": raw})
        elif args.cycles:
            report(f"orchard_cycles_{args.width}x{args.height}", cycles(args, Path(d)), vars(args))
        elif args.build:
            name = f"{args.preset}_build" + ("_instanced" if args.instanced else "") + (f"_ld{args.leaf_density:g}" if args.leaf_density else "")
            report(name, build(args, Path(d)), vars(args))
        else:
            report(f"{args.preset}_sampling", sampling(args, Path(d)), vars(args))


if __name__ == "__main__":
    main()
