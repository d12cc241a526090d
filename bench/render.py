"""Benchmarks of hwangmod's Cycles render.

Default: the presets side by side (``--presets volume,orchard``, each scenes/<preset>.toml as shipped, the
orchard with the sized models), 640x480, 32 spp, adaptive sampling off, ``--scenes`` x 2 views, ``--runs``
fresh processes per preset (alternating order): each preset's **time budget** — wall s/image per stage
(process start + imports, sampling, scene build, Cycles RGB render, label render, depth noise and camera
effects when on, annotation, writing, finalize; min / median / max), its share of the wall and CPU s/image
(``--baseline`` an earlier results file: each stage's median against it, so a regression shows by
stage) — images/hour, peak RSS; then one process over a ``--memory-scenes`` orchard shard (160x120,
4 spp): RSS after every scene. Results: bench/results/render_presets.json.

``--bare``: hwangmod's Cycles render of a job against a BARE Cycles render of the same SceneSpecs.

Scene: the volume preset with 10 fruit and 20 leaves, 640x480, ``--samples`` spp with adaptive sampling
OFF (``adaptive_threshold = 0``), so both sides trace exactly the job's sample count; no denoiser, 4 light
bounces (set in the job, whatever the preset's default quality); filter and threads are the job's defaults
and go into the .blend unchanged.

Per run, each side is one fresh process timed from outside (process start and ``import bpy`` included):

* **hwangmod**: ``render_job`` on the job (sample -> build -> Cycles with depth + index passes into a
  multilayer EXR -> decode -> annotate -> write BOP files -> finalize); the stages come from its summary.
* **bare**: plain bpy, no hwangmod module imported: open the .blend that hwangmod's renderer built from
  the same ``scene_spec.json`` (exported once, untimed, before the first bare run), disable the Z and
  object-index passes, output an 8-bit PNG of the Combined pass, set each view's camera matrix and Cycles
  seed, ``bpy.ops.render.render(write_still=True)``.

"wall / bare wall" divides the two process walls of the same run; the sides alternate in order from run
to run. Every figure is given as min / median / max over ``--runs`` runs (none is best-of-N).
Run: .venv/bin/python bench/render.py [--runs 3] [--scenes 2] [--samples 32] [--width 640 --height 480]
     [--presets volume,orchard] [--baseline old.json] [--memory-scenes 50] [--bare]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from _common import report, spread  # noqa: E402
from hwangmod.farm.job import job_toml  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
TAG = "BENCH_JSON "

HWANGMOD = r"""
import json, sys, time
t0 = time.perf_counter()
from hwangmod.farm.runner import render_job
s = render_job(sys.argv[1], out=sys.argv[2], progress=False)
import resource
ru = resource.getrusage(resource.RUSAGE_SELF)
print("BENCH_JSON " + json.dumps({"images": s.images, "stages": dict(s.stages), "stages_cpu": dict(s.stages_cpu),
                                  "cpu_s": ru.ru_utime + ru.ru_stime, "in_process_s": time.perf_counter() - t0,
                                  "peak_rss_mb": ru.ru_maxrss / 1024}))
"""

# one process renders a long shard (one render_job, as a farm node does): resident memory after each scene
MEMORY = r"""
import json, os, sys
from pathlib import Path
from hwangmod.farm.runner import render_job
page = os.sysconf("SC_PAGE_SIZE") / 2**20
mem = []
def sample(k, summary):  # after each completed scene
    mem.append(int(Path("/proc/self/statm").read_text().split()[1]) * page)
render_job(sys.argv[1], out=sys.argv[2], progress=False, on_scene_done=sample)
print("BENCH_JSON " + json.dumps({"rss_mb": mem}))
"""

# untimed: hwangmod's own renderer builds each saved SceneSpec once; the .blend and the view cameras are saved
EXPORT = r"""
import json, sys
from pathlib import Path
from hwangmod.bop.layout import DatasetLayout
from hwangmod.farm.job import load_job
from hwangmod.core.geometry import M_PER_MM, blender_matrix_world
from hwangmod.render.blender import BlenderRenderer
from hwangmod.scene.spec import load_spec
import bpy
job, data, out = load_job(sys.argv[1]), Path(sys.argv[2]), Path(sys.argv[3])
j = job.job
assets = job.assets()
renderer = BlenderRenderer(job.render)
scenes = []
for k in range(j["scenes"]):
    spec = load_spec(DatasetLayout(data).scene(j["split"], k).scene_spec)
    renderer.build(spec, assets)
    views = []
    for v in spec["views"]:
        M = blender_matrix_world(v["R_w2c"], v["t_w2c"])
        M[:3, 3] *= M_PER_MM
        views.append({"matrix_world": M.tolist(), "seed": int(v["cycles_seed"])})
    path = out / f"scene_{k}.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path), copy=True)
    scenes.append({"blend": str(path), "views": views})
(out / "scenes.json").write_text(json.dumps(scenes))
"""

# timed: plain bpy only
BARE = r"""
import json, sys, time
t0 = time.perf_counter()
import bpy
from mathutils import Matrix
t_import = time.perf_counter() - t0
scenes, out, samples = json.load(open(sys.argv[1])), sys.argv[2], int(sys.argv[3])
load_s = render_s = 0.0
n = 0
for k, s in enumerate(scenes):
    t = time.perf_counter()
    bpy.ops.wm.open_mainfile(filepath=s["blend"])
    sc = bpy.context.scene
    vl = sc.view_layers[0]
    vl.use_pass_z = False
    vl.use_pass_object_index = False
    sc.cycles.use_adaptive_sampling = False
    sc.cycles.samples = samples
    st = sc.render.image_settings
    st.media_type = "IMAGE"
    st.file_format = "PNG"
    st.color_depth = "8"
    load_s += time.perf_counter() - t
    for i, v in enumerate(s["views"]):
        sc.camera.matrix_world = Matrix(v["matrix_world"])
        sc.cycles.seed = v["seed"]
        sc.render.filepath = f"{out}/{k:03d}_{i:03d}.png"
        t = time.perf_counter()
        bpy.ops.render.render(write_still=True)
        render_s += time.perf_counter() - t
        n += 1
print("BENCH_JSON " + json.dumps({"images": n, "import_s": t_import, "load_s": load_s, "render_s": render_s,
                                  "passes": [p for p in ("use_pass_z", "use_pass_object_index", "use_pass_normal")
                                             if getattr(vl, p)], "adaptive": sc.cycles.use_adaptive_sampling,
                                  "samples": sc.cycles.samples}))
"""


def _child(code: str, *args) -> tuple[float, dict]:
    """Run ``code`` in a fresh interpreter; -> (wall s including process start, its BENCH_JSON record)."""
    t = time.perf_counter()
    p = subprocess.run([sys.executable, "-c", code, *map(str, args)], capture_output=True, text=True, cwd=REPO)
    wall = time.perf_counter() - t
    if p.returncode != 0:
        sys.exit(f"bench/render.py: child process failed:\n{p.stderr[-2000:]}")
    lines = [ln for ln in p.stdout.splitlines() if ln.startswith(TAG)]
    return wall, (json.loads(lines[-1][len(TAG):]) if lines else {})


def _same_images(png_dir: Path, data: Path, scenes: int) -> dict:
    """Proof that both sides rendered the same scene: the bare PNG against hwangmod's RGB (JPEG q95 in
    train_pbr, so not bit-equal) -> mean |difference| (8-bit levels) and the fraction of pixels off by > 16."""
    import cv2
    import numpy as np

    from hwangmod.bop.layout import DatasetLayout

    diffs, jpeg_only = [], []
    for png in sorted(png_dir.glob("*.png")):
        k, i = map(int, png.stem.split("_"))
        ours = cv2.imread(str(DatasetLayout(data).scene("train_pbr", k).rgb(i)), cv2.IMREAD_COLOR).astype(int)
        bare = cv2.imread(str(png), cv2.IMREAD_COLOR)
        diffs.append(np.abs(bare.astype(int) - ours).max(axis=2))
        jpg = cv2.imdecode(cv2.imencode(".jpg", bare, [cv2.IMWRITE_JPEG_QUALITY, 95])[1], cv2.IMREAD_COLOR)
        jpeg_only.append(np.abs(bare.astype(int) - jpg).max(axis=2))
    dd = np.stack(diffs)
    return {"mean_abs_levels": float(dd.mean()), "frac_over_16": float((dd > 16).mean()), "images": len(diffs),
            "jpeg_q95_alone_mean_abs_levels": float(np.stack(jpeg_only).mean())}


def _job(d: Path, a, preset: str | None = None, scenes: int | None = None, width=None, height=None, samples=None,
         name="job") -> Path:
    """A job of ``preset`` (scenes/<preset>.toml as shipped); without one, the bare comparison's volume variant
    (10 fruit, 20 leaves). Adaptive sampling off, so every image traces exactly ``samples``; no denoiser and
    4 bounces whatever the preset's own default quality (so the figures stay comparable over time)."""
    if preset is None:
        text = (REPO / "scenes" / "volume.toml").read_text()
        text = text.replace("count = [6, 12]", "count = 10").replace("count = [12, 24]", "count = 20")
        (d / "bench.toml").write_text(text)
        scene = d / "bench.toml"
    else:
        scene = REPO / "scenes" / f"{preset}.toml"
    models = REPO / ("meshes/sizes/models" if preset == "orchard" and (REPO / "meshes/sizes/models").is_dir()
                     else "meshes/models")
    (d / f"{name}.toml").write_text(job_toml(
        job={"scenes": scenes or a.scenes, "seed": 3, "scene": scene, "output": d / "out", "models": models,
             "occluders": REPO / "meshes/occluders"},
        render={"width": width or a.width, "height": height or a.height, "samples": samples or a.samples,
                "adaptive_threshold": getattr(a, "adaptive", 0.0), "denoiser": "none", "light_bounces": 4}))
    return d / f"{name}.toml"


STAGES = ("sample", "build", "render", "label pass", "depth noise", "effects", "annotate", "write", "finalize")
# the time budget's rows: the runner's stages (farm/pipeline.py) under their names here
BUDGET = {"sample": "sampling (SceneSpec)", "build": "scene build", "render": "Cycles RGB render",
          "label pass": "label render (1 spp, 0.01 px)", "depth noise": "depth noise", "effects": "camera effects",
          "annotate": "annotation (masks, gt_info)", "write": "writing (BOP files, rename)", "finalize": "finalize"}
START = "process start + imports + engine init"


def budget_rows(name: str, runs: list[dict], baseline: dict | None = None) -> list[dict]:
    """One preset's time budget: per stage, wall s per image (min / median / max over the runs), its share
    of the median wall, and CPU s per image (this process, every thread: ``process_time``; the label
    render's CPU stays in the RGB render's). "process start ..." is the wall (CPU) left outside the stages.
    ``baseline``: {stage: median wall s/image} of an earlier run -> a "vs baseline" column (ratio)."""
    n = runs[0]["images"]
    walls = [x["wall_s"] / n for x in runs]
    per = {START: ([(x["wall_s"] - sum(x["stages"].values())) / n for x in runs],
                   [(x.get("cpu_s", 0.0) - sum(x.get("stages_cpu", {}).values())) / n for x in runs])}
    for k in STAGES:
        if any(k in x["stages"] for x in runs):
            per[BUDGET[k]] = ([x["stages"].get(k, 0.0) / n for x in runs],
                              [x.get("stages_cpu", {}).get(k, 0.0) / n for x in runs])
    per["wall (process incl. start)"] = (walls, [x.get("cpu_s", 0.0) / n for x in runs])
    med_wall = spread(walls)["median"]
    rows = []
    for stage, (wall, cpu) in per.items():
        w, c = spread(wall), spread(cpu)
        row = {"preset": name, "stage": stage, "runs": w["runs"], "min_s_per_image": w["min"],
               "median_s_per_image": w["median"], "max_s_per_image": w["max"],
               "share_of_wall": f"{100 * w['median'] / med_wall:.1f} %",
               "cpu_s_per_image": "in RGB render" if stage == BUDGET["label pass"] else c["median"]}
        if baseline is not None:
            b = baseline.get(stage)
            row["vs_baseline"] = f"{w['median'] / b:.2f}x" if b else "-"
        rows.append(row)
    return rows


def _baseline(path) -> dict:
    """{preset: {stage: median s/image}} from an earlier bench/results/render_presets.json."""
    if not path:
        return {}
    out: dict = {}
    for r in json.loads(Path(path).read_text())["rows"]:
        out.setdefault(r["preset"], {})[r["stage"]] = r["median_s_per_image"]
    return out


def presets_bench(a) -> None:
    """Each preset's job in fresh processes, alternating presets run by run: its time budget (s/image per
    stage, share, CPU s), images/hour, peak RSS; then one process over a long orchard shard: RSS after
    every scene."""
    names = a.presets.split(",")
    runs = {p: [] for p in names}
    base = _baseline(a.baseline)
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        jobs = {p: _job(d, a, p, name=p) for p in names}
        for r in range(a.runs):
            for p in (names if r % 2 == 0 else names[::-1]):
                wall, rec = _child(HWANGMOD, jobs[p], d / f"{p}{r}")
                runs[p].append({"wall_s": wall, **rec})
                print(f"run {r + 1}/{a.runs} {p}: {wall:.1f} s", file=sys.stderr)
        mem = None
        if a.memory_scenes:
            mjob = _job(d, a, "orchard" if "orchard" in names else names[0], scenes=a.memory_scenes, width=160,
                        height=120, samples=4, name="memory")
            mem = _child(MEMORY, mjob, d / "memory-out")[1]["rss_mb"]
    rows = []
    for p in names if a.runs else []:
        rows += budget_rows(p, runs[p], base.get(p) if a.baseline else None)
        n = runs[p][0]["images"]
        for stage, values in (("images/hour", [3600 * n / x["wall_s"] for x in runs[p]]),
                              ("peak RSS, MB", [x["peak_rss_mb"] for x in runs[p]])):
            sp = spread(values)
            rows.append({"preset": p, "stage": stage, "runs": sp["runs"], "min_s_per_image": sp["min"],
                         "median_s_per_image": sp["median"], "max_s_per_image": sp["max"]})
    if len(names) == 2 and a.runs:
        a0, b0 = (runs[p] for p in names)
        sp = spread([y["wall_s"] / y["images"] / (x["wall_s"] / x["images"]) for x, y in zip(a0, b0)])
        rows.append({"preset": f"{names[1]} / {names[0]}", "stage": "wall per image ratio (same run)", "runs": sp["runs"],
                     "min_s_per_image": sp["min"], "median_s_per_image": sp["median"], "max_s_per_image": sp["max"]})
    if mem:
        k = len(mem)
        half = mem[k // 2:]
        slope = (half[-1] - half[0]) / max(len(half) - 1, 1)
        for i in sorted({0, 9, k // 2, k - 1} & set(range(k))):
            rows.append({"preset": "memory", "stage": f"RSS after scene {i + 1} of {k} (160x120, 4 spp), MB", "runs": 1,
                         "min_s_per_image": mem[i], "median_s_per_image": mem[i], "max_s_per_image": mem[i]})
        rows.append({"preset": "memory", "stage": "RSS slope over the second half, MB/scene", "runs": 1,
                     "min_s_per_image": slope, "median_s_per_image": slope, "max_s_per_image": slope})
    report("render_presets", rows, meta={"width": a.width, "height": a.height, "samples": a.samples,
                                         "adaptive_threshold": a.adaptive, "scenes": a.scenes, "runs": runs, "memory_rss_mb": mem})


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--scenes", type=int, default=2)
    ap.add_argument("--samples", type=int, default=32)
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    ap.add_argument("--presets", default="volume,orchard", help="comma-separated scenes/*.toml presets to compare")
    ap.add_argument("--memory-scenes", type=int, default=50, help="orchard scenes in the memory run (0: skip)")
    ap.add_argument("--adaptive", type=float, default=0.0,
                    help="presets mode: Cycles' adaptive sampling threshold (0 = off: exactly --samples per pixel)")
    ap.add_argument("--baseline", help="presets mode: an earlier bench/results/render_presets.json (copy it first): "
                    "each stage's median against it")
    ap.add_argument("--bare", action="store_true", help="instead: hwangmod against a bare Cycles render")
    a = ap.parse_args()
    if not a.bare:
        presets_bench(a)
        return
    hw_runs, bare_runs = [], []
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        job = _job(d, a)
        blends = d / "blend"
        for r in range(a.runs):
            order = ("hw", "bare") if r % 2 == 0 else ("bare", "hw")
            if r == 0:  # the bare side needs the .blend files, exported from the first hwangmod output
                order = ("hw", "bare")
            for side in order:
                if side == "hw":
                    wall, rec = _child(HWANGMOD, job, d / f"out{r}")
                    hw_runs.append({"wall_s": wall, **rec})
                    if not blends.exists():
                        blends.mkdir()
                        _child(EXPORT, job, d / f"out{r}", blends)
                else:
                    (d / f"png{r}").mkdir()
                    wall, rec = _child(BARE, blends / "scenes.json", d / f"png{r}", a.samples)
                    assert not rec["passes"] and not rec["adaptive"] and rec["samples"] == a.samples, rec
                    rec["rgb_diff"] = _same_images(d / f"png{r}", d / "out0", a.scenes)
                    bare_runs.append({"wall_s": wall, **rec})
            print(f"run {r + 1}/{a.runs}: hwangmod {hw_runs[-1]['wall_s']:.1f} s, bare {bare_runs[-1]['wall_s']:.1f} s",
                  file=sys.stderr)
    n = hw_runs[0]["images"]
    assert all(x["images"] == n for x in hw_runs + bare_runs), "both sides must render the same images"
    rows = []

    def row(side, stage, values, per_image=True):
        s = spread(values)
        rows.append({"side": side, "stage": stage, "runs": s["runs"], "min_s": s["min"], "median_s": s["median"],
                     "max_s": s["max"], "median_per_image_s": s["median"] / n if per_image else ""})

    row("hwangmod", START, [x["wall_s"] - sum(x["stages"].values()) for x in hw_runs])
    labels = {**BUDGET, "render": "Cycles render (depth + index passes, EXR write + decode)"}
    for k in STAGES:
        if any(k in x["stages"] for x in hw_runs):
            row("hwangmod", labels[k], [x["stages"].get(k, 0.0) for x in hw_runs])
    row("hwangmod", "wall (process incl. start)", [x["wall_s"] for x in hw_runs])
    row("bare", "process start + import bpy", [x["wall_s"] - x["load_s"] - x["render_s"] for x in bare_runs])
    row("bare", "open .blend + set passes/output", [x["load_s"] for x in bare_runs])
    row("bare", "Cycles render (Combined only, PNG write)", [x["render_s"] for x in bare_runs])
    row("bare", "wall (process incl. start)", [x["wall_s"] for x in bare_runs])
    row("ratio", "hwangmod wall / bare wall", [h["wall_s"] / b["wall_s"] for h, b in zip(hw_runs, bare_runs)], False)
    row("ratio", "hwangmod render stage / bare render", [h["stages"]["render"] / b["render_s"]
                                                        for h, b in zip(hw_runs, bare_runs)], False)
    row("rate", f"hwangmod images/hour ({a.width}x{a.height}, {a.samples} spp, adaptive off)",
        [3600 * n / x["wall_s"] for x in hw_runs], False)
    diff = [b["rgb_diff"] for b in bare_runs]
    print(f"same scene check (bare PNG vs hwangmod RGB JPEG, {diff[0]['images']} images per run): mean |diff| "
          f"{min(x['mean_abs_levels'] for x in diff):.2f}-{max(x['mean_abs_levels'] for x in diff):.2f} levels, "
          f"pixels off by > 16 levels: {max(x['frac_over_16'] for x in diff):.2%} at most; JPEG q95 of the bare PNG "
          f"alone: {max(x['jpeg_q95_alone_mean_abs_levels'] for x in diff):.2f} levels")
    report("render", rows, meta={"images_per_run": n, "samples": a.samples, "adaptive_sampling": False,
                                 "width": a.width, "height": a.height, "hwangmod_runs": hw_runs,
                                 "bare_runs": bare_runs})


if __name__ == "__main__":
    main()
