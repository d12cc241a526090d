"""Benchmark: the orchard preset — tree generation, sampling, triangle counts, and (``--cycles``) Cycles time
per image of orchard vs volume.

Sampling (no bpy): for each of ``--scenes`` scenes of a job on scenes/orchard.toml, with every generator
cache cleared first (cold, as in a fresh render process): ``tree gen s`` regenerates the scene's generated
meshes from its spec (main tree, 4 neighbours, ground), ``sample s`` is ``sample_scene`` itself (it builds
the trees it needs, hangs fruit, tests collisions and the views' visibility at 1/4 size). Figures are
min / median / max over the scenes.

Cycles (``--cycles``): one fresh process per preset runs ``render_job`` on ``--scenes`` scenes x ``--views``
views at ``--width`` x ``--height``, ``--samples`` spp (adaptive sampling off, no denoiser, 4 bounces),
and reports its stages per image: build, render, annotate+write.
Run: .venv/bin/python bench/orchard.py [--scenes 5] [--cycles --width 320 --height 240 --samples 32]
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

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

JOB = """
[job]
name = "bench-{preset}"
scenes = {scenes}
views = {views}
seed = 1
scene = "{repo}/scenes/{preset}.toml"
output = "{out}"
models = "{repo}/meshes/models"
occluders = "{repo}/meshes/occluders"
[render]
width = {width}
height = {height}
samples = {samples}
adaptive_threshold = 0.0
denoiser = "none"
light_bounces = 4
"""

RUN = r"""
import json, sys
from hwangmod.farm.runner import render_job
s = render_job(sys.argv[1], progress=False)
print("BENCH_JSON " + json.dumps({"images": s.images, "stages": dict(s.stages)}))
"""


def _clear_caches():
    from hwangmod.scene import assets, ground, tree

    for f in (tree._skeleton, tree._leaves, tree._tree_parts, ground._ground, assets._generated_shape):
        f.cache_clear()


def sampling(args, tmp: Path) -> list[dict]:
    from hwangmod.farm.job import load_job
    from hwangmod.scene.assets import load_assets
    from hwangmod.scene.presets import load_preset
    from hwangmod.scene.sampler import sample_scene

    p = tmp / "orchard.toml"
    p.write_text(JOB.format(preset="orchard", scenes=args.scenes, views=2, repo=REPO, out=tmp / "o", width=640,
                            height=480, samples=1))
    job = load_job(p)
    j = job.job
    assets = load_assets(j["models"], j["occluders"], [1, 2], j["models_eval"])
    preset = load_preset(j["scene"])
    gen_s, samp_s, tris, fruit = [], [], {}, []
    for k in range(args.scenes):
        _clear_caches()
        t = time.perf_counter()
        spec = sample_scene(preset, job.sampling(), assets, k)
        samp_s.append(time.perf_counter() - t)
        _clear_caches()
        t = time.perf_counter()
        shapes = [assets.occluder_shape(o) for o in spec["occluders"]]
        gen_s.append(time.perf_counter() - t)
        for o, s in zip(spec["occluders"], shapes):
            tris.setdefault(o["kind"], []).append(len(s.mesh.faces))
        tris.setdefault("total", []).append(sum(len(s.mesh.faces) for s in shapes))
        fruit.append(len(spec["fruits"]))
    rows = [{"what": "tree gen s/scene", **{k: f"{v:.3f}" for k, v in spread(gen_s).items() if k != "runs"}},
            {"what": "sample s/scene", **{k: f"{v:.3f}" for k, v in spread(samp_s).items() if k != "runs"}},
            {"what": "fruit/scene", **{k: f"{v:.0f}" for k, v in spread(fruit).items() if k != "runs"}}]
    for kind, v in tris.items():
        per_tree = [x for x in v]
        rows.append({"what": f"triangles {kind}", **{k: f"{x:.0f}" for k, x in spread(per_tree).items() if k != "runs"}})
    return rows


def cycles(args, tmp: Path) -> list[dict]:
    rows = []
    for preset in ("volume", "orchard"):
        p = tmp / f"{preset}.toml"
        p.write_text(JOB.format(preset=preset, scenes=args.scenes, views=args.views, repo=REPO, out=tmp / preset,
                                width=args.width, height=args.height, samples=args.samples))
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


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenes", type=int, default=5)
    ap.add_argument("--views", type=int, default=2)
    ap.add_argument("--cycles", action="store_true")
    ap.add_argument("--width", type=int, default=320)
    ap.add_argument("--height", type=int, default=240)
    ap.add_argument("--samples", type=int, default=32)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        if args.cycles:
            report(f"orchard_cycles_{args.width}x{args.height}", cycles(args, Path(d)), vars(args))
        else:
            report("orchard_sampling", sampling(args, Path(d)), vars(args))


if __name__ == "__main__":
    main()
