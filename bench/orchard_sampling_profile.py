"""Profile / fingerprint orchard sampling: ``sample_scene`` of a preset's scenes under cProfile (CPU seconds).

Writes a 640x480, 2-view job on ``scenes/<preset>.toml`` (job seed ``--seed``, meshes/sizes/models), samples
scenes 0..``--scenes``-1 (generator caches cleared before each, as in a fresh render process), prints the
CPU seconds (``time.process_time``) per scene, the fruit count and a SHA-256 of each scene's spec JSON (so a
speed-up can be checked to leave the sampled scene unchanged), and with ``--profile`` the cProfile top
functions by cumulative / own time.
Run: .venv/bin/python bench/orchard_sampling_profile.py --preset orchard_hedgerow --scenes 2 [--profile]
"""

from __future__ import annotations

import argparse
import cProfile
import hashlib
import json
import pstats
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def _spec_hash(spec) -> str:
    from hwangmod.scene.spec import spec_to_plain

    return hashlib.sha256(json.dumps(spec_to_plain(spec), sort_keys=True).encode()).hexdigest()[:16]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--preset", default="orchard_hedgerow")
    ap.add_argument("--scenes", type=int, default=2)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--models", default=str(REPO / "meshes" / "sizes" / "models"))
    ap.add_argument("--profile", action="store_true")
    ap.add_argument("--top", type=int, default=35)
    ap.add_argument("--dump", default="", help="also write the cProfile stats to this file (pstats)")
    args = ap.parse_args()
    from hwangmod.farm.job import job_toml, load_job
    from hwangmod.scene.assets import clear_generator_caches, load_assets
    from hwangmod.scene.sampler import sample_scene

    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "job.toml"
        p.write_text(job_toml(
            job={"name": "profile", "scenes": args.scenes, "views": 2, "seed": args.seed,
                 "scene": f"{REPO}/scenes/{args.preset}.toml", "output": Path(d) / "out", "models": args.models,
                 "occluders": REPO / "meshes" / "occluders"},
            render={"width": 640, "height": 480, "samples": 1}))
        job = load_job(p)
        j = job.job
        assets = load_assets(j["models"], j["occluders"], [1, 2], j["models_eval"])
        prof = cProfile.Profile() if args.profile else None
        for k in range(args.scenes):
            clear_generator_caches()
            t = time.process_time()
            if prof:
                prof.enable()
            spec = sample_scene(job.preset, job.sampling(), assets, k)
            if prof:
                prof.disable()
            dt = time.process_time() - t
            print(json.dumps({"scene": k, "cpu_s": round(dt, 3), "fruit": len(spec["fruits"]),
                              "hash": _spec_hash(spec)}), flush=True)
        if prof:
            if args.dump:
                prof.dump_stats(args.dump)
            st = pstats.Stats(prof)
            st.sort_stats("cumulative").print_stats(args.top)
            st.sort_stats("tottime").print_stats(args.top)


if __name__ == "__main__":
    main()
