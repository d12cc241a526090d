"""The peel node tree's cost on issue 31's job, variants alternated in one process (CPU seconds).

    python bench/peel_cost.py [--scenes 2] [--views 2] [--rounds 2] [--samples 16] [--variants base,cheap]

The job is bench/peers.py's hwangmod job (meshes/models, 10 fruit, volume layout without leaves or
branches, 640x480, adaptive 0.01, 3 bounces, no denoiser, filter 0.01 px). Its scene specs are sampled
once; then, round by round and scene by scene, every variant of :mod:`hwangmod.render.peel`'s switches
(``VARIANTS``, the order rotated per scene) builds and renders the same views with ``BlenderRenderer``
(one render thread, so the CPU seconds, ``time.process_time`` around ``render_view``, are not inflated by
the other core's load). Printed per variant: render CPU s per image (min / median / max over the rounds'
scene means) and the median ratio to the first variant within each round and scene. Labels (index, depth)
are compared with the first variant's: they must be identical.

On the shared 2-core machine these CPU seconds varied by up to 70 % between rounds (load 10-21), more than
the variants differ: bench/instructions.py counts a render's instructions instead (load-independent).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

# each variant: the peel module's switches (unnamed ones keep their defaults)
OLD = {"NOISE_DETAIL": {"mottle": 3.0, "spots": 4.0, "fine": 2.0, "scar": 3.0, "soot": 5.0},
       "INDIRECT_COLOR": "full", "FINE_RELIEF": "noise"}
CHEAP = {"NOISE_DETAIL": {**OLD["NOISE_DETAIL"], "fine": 0.0, "spots": 3.0, "mottle": 2.0}, "INDIRECT_COLOR": "base"}
VARIANTS = {
    "before": OLD,
    "base": {},
    "fine0": {"NOISE_DETAIL": {**OLD["NOISE_DETAIL"], "fine": 0.0}},
    "spots2": {"NOISE_DETAIL": {**OLD["NOISE_DETAIL"], "spots": 2.0, "mottle": 2.0}},
    "indirect": {"INDIRECT_COLOR": "base"},
    "cells": {"FINE_RELIEF": "cells"},
    "cheap": CHEAP,
    "cheap+cells": {**CHEAP, "FINE_RELIEF": "cells"},
}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", type=int, default=2)
    ap.add_argument("--views", type=int, default=2)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--samples", type=int, default=16)
    ap.add_argument("--variants", default="before,base")
    ap.add_argument("--repeats", type=int, default=3, help="renders of each view per build (the least CPU counts)")
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    a = ap.parse_args(argv)
    from peers import hw_job

    from hwangmod.farm.job import load_job
    from hwangmod.farm.runner import job_obj_ids
    from hwangmod.render import peel
    from hwangmod.render.blender import BlenderRenderer
    from hwangmod.scene.assets import load_assets
    from hwangmod.scene.sampler import sample_scene

    names = a.variants.split(",")
    defaults = {k: getattr(peel, k) for k in ("NOISE_DETAIL", "INDIRECT_COLOR", "FINE_RELIEF", "GLAND_NORMAL",
                                              "DETAIL_FOR_CAMERA_RAYS_ONLY")}
    with tempfile.TemporaryDirectory() as d:
        job = load_job(hw_job(Path(d), SimpleNamespace(seed=3, adaptive=0.01, bounces=3), a.samples, a.scenes,
                                a.views, a.width, a.height))
        j = job.job
        assets = load_assets(j["models"], j["occluders"], job_obj_ids(job), j["models_eval"], job.path)
        scenes = [sample_scene(job.preset, job.sampling(), assets, k) for k in range(a.scenes)]
    from hwangmod.render import materials

    cpu: dict = {n: [] for n in names}
    ratio: dict = {n: [] for n in names}
    for k, spec in enumerate(scenes):
        ren = BlenderRenderer(dict(job.render, threads=1))
        ren.build(spec, assets)
        bpy = ren.bpy
        mats = {}
        for n in names:  # every variant's peel materials on the same built scene
            for key, v in {**defaults, **VARIANTS[n]}.items():
                setattr(peel, key, v)
            mats[n] = [materials.peel(bpy, f"{n}_{i}", f["appearance"]) for i, f in enumerate(spec["fruits"])]
        obs = [bpy.data.objects[f"fruit_{i:03d}"] for i in range(len(spec["fruits"]))]
        for view in spec["views"][: a.views]:
            ren.render_view(view)  # the first render's scene sync (BVH), untimed
            first = {}
            for r in range(a.rounds):
                got = {}
                for n in (names if r % 2 == 0 else names[::-1]):  # ABC.., ..CBA: drift cancels
                    for ob, m in zip(obs, mats[n]):
                        ob.active_material = m
                    t = time.process_time()
                    p = ren.render_view(view)
                    got[n] = time.process_time() - t
                    first.setdefault(n, p)
                for n in names:
                    cpu[n].append(got[n])
                    ratio[n].append(got[n] / got[names[0]])
                print(f"scene {k} round {r + 1}: " + ", ".join(f"{n} {got[n]:.2f}" for n in names), flush=True)
            for n in names:
                same = all(np.array_equal(first[n][x], first[names[0]][x]) for x in ("index", "depth_mm"))
                if not same:
                    print(f"scene {k}: {n}'s labels differ from {names[0]}'s", flush=True)
        ren.close()
    for key, v in defaults.items():
        setattr(peel, key, v)
    for n in names:
        c = cpu[n]
        print(f"{n:10s} CPU s/image {min(c):.2f} / {statistics.median(c):.2f} / {max(c):.2f}   "
              f"ratio to {names[0]}: {min(ratio[n]):.3f} / {statistics.median(ratio[n]):.3f} / {max(ratio[n]):.3f}")


if __name__ == "__main__":
    main()
