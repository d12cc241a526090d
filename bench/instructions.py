"""Render cost in instructions (issue 31): one Cycles render of the peer job, counted by callgrind.

    python bench/instructions.py [--width 160 --height 120 --samples 16 --views-per-scene 2] SETTING ...

SETTING: ``today`` (the working tree as it is), ``procedural-dome`` (the dome's voronoi evaluated per
shading point and its triangles light-sampled, as before issue 31's dome bake), ``old-peel`` (fa03052's plain
peel, bench/realism_fruit.py's ``old_peel``) or a variant of bench/peel_cost.py's ``VARIANTS``. Each runs in
its own ``valgrind --tool=callgrind --instr-atstart=no`` process: bench/peers.py's hwangmod job (seed 3),
scene 0, view 0 (K scaled to the size), one render thread; after an untimed first render, instrumentation is
switched on (``callgrind_control -i on``) around one ``render_view``. Prints the instructions executed in
it: exactly repeatable and independent of the machine's load (on the shared 2-core machine CPU seconds of
the same render varied by up to 70 %), though not time. Needs valgrind; takes ~1 min per setting.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "bench"))
sys.path.insert(0, str(REPO))


def child(setting: str, w: int, h: int, spp: int, views: int) -> None:
    from types import SimpleNamespace

    from peers import hw_job

    from hwangmod.farm.job import load_job
    from hwangmod.farm.runner import job_obj_ids
    from hwangmod.render import materials, peel
    from hwangmod.render.blender import BlenderRenderer
    from hwangmod.scene.assets import load_assets
    from hwangmod.scene.sampler import sample_scene

    job = load_job(hw_job(Path(tempfile.mkdtemp()), SimpleNamespace(seed=3, adaptive=0.01, bounces=3), spp, 1, views, w, h))
    j = job.job
    assets = load_assets(j["models"], j["occluders"], job_obj_ids(job), j["models_eval"], job.path)
    spec = sample_scene(job.preset, job.sampling(), assets, 0)
    if setting == "procedural-dome":
        materials.BAKE_DOME = False
    elif setting == "old-peel":
        import realism_fruit

        materials.peel = realism_fruit.old_peel
    elif setting != "today":
        import peel_cost

        for k, v in peel_cost.VARIANTS[setting].items():
            setattr(peel, k, v)
    ren = BlenderRenderer(dict(job.render, threads=1))
    ren.build(spec, assets)
    ren.render_view(spec["views"][0])
    subprocess.run(["callgrind_control", "-i", "on", str(os.getpid())], capture_output=True)
    ren.render_view(spec["views"][0])
    subprocess.run(["callgrind_control", "-i", "off", str(os.getpid())], capture_output=True)
    print("BACKGROUND", spec["background"]["kind"], flush=True)
    os._exit(0)  # bpy's teardown is not counted and not waited for


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("settings", nargs="+")
    ap.add_argument("--width", type=int, default=160)
    ap.add_argument("--height", type=int, default=120)
    ap.add_argument("--samples", type=int, default=16)
    ap.add_argument("--views-per-scene", type=int, default=2, help="the job's views (the sampled scene depends on it)")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.child:
        return child(a.settings[0], a.width, a.height, a.samples, a.views_per_scene)
    if not shutil.which("valgrind"):
        print("bench/instructions.py: skipped: no valgrind on PATH")
        return
    base = None
    for s in a.settings:
        with tempfile.TemporaryDirectory() as d:
            r = subprocess.run(["valgrind", "--tool=callgrind", "--instr-atstart=no", f"--callgrind-out-file={d}/cg.out",
                                sys.executable, __file__, "--child", s, "--width", str(a.width), "--height",
                                str(a.height), "--samples", str(a.samples), "--views-per-scene", str(a.views_per_scene)],
                               capture_output=True, text=True, cwd=REPO)
        m = re.search(r"Collected : (\d+)", r.stderr)
        kind = re.search(r"BACKGROUND (\w+)", r.stdout)
        if not m or not kind:
            sys.exit(f"bench/instructions.py: the {s} run failed:\n{r.stderr[-2000:]}")
        n = int(m.group(1))
        base = base or n
        print(f"{s:18s} {kind.group(1):8s} {n / 1e6:10.1f} M instructions  {100 * (n / base - 1):+6.1f} %", flush=True)


if __name__ == "__main__":
    main()
