"""Benchmark: ``hwangmod mesh prepare`` (hwangmod.mesh.prepare.prepare) of scans -> 5k-face BOP models.

Inputs: (1) a 500k-face procedural citrus scan with artefacts (floating fragments, holes, noise), written
as a binary PLY first; (2) real scans from the pymeshlab wheel's sample meshes: ``rangemaps/face000.ply``
(one range map of a face scan, mm, 166k faces, open, ~20 pieces) and ``bunny.obj`` (the Stanford bunny,
a closed range-scan reconstruction, read as cm). Each prepare runs in a fresh process (so peak RSS is its
own); ``--runs`` runs per input, reported as min / median / max (none is best-of-N).
Run: .venv/bin/python bench/mesh.py [--runs 3]   (prints a table, writes bench/results/mesh.json)
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from _common import report, spread  # noqa: E402

SYNTHETIC = r"""
import sys
import numpy as np, fast_simplification
from hwangmod.mesh import procedural
from hwangmod.bop.ply import MeshData, write_bop_ply
clean = procedural.citrus("ripe", seed=1, subdivisions=8)  # 1.3M faces
v, f = fast_simplification.simplify(clean.vertices.astype("f4"), clean.faces.astype("i4"), 1 - 520_000 / clean.n_faces)
src = MeshData(np.asarray(v, float), np.asarray(f, "i8"), procedural.peel_rgb(1.0, len(v), np.zeros(len(v))))
write_bop_ply(sys.argv[1], procedural.add_scan_artifacts(src, seed=1), binary=True)
"""

PREPARE = r"""
import sys, time, json, resource
from hwangmod.mesh.prepare import prepare
r0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
t = time.perf_counter()
rep = prepare(sys.argv[1], out_dir=sys.argv[2], target_faces=5000, units=sys.argv[3])
dt = time.perf_counter() - t
print(json.dumps({"faces_in": rep.faces_before, "faces_out": rep.faces_after, "prepare_s": dt,
                  "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
                  "rss_before_mb": r0 / 1024, "watertight": rep.watertight, "units": rep.units,
                  "components_removed": rep.components_removed, "holes_closed": rep.holes_closed,
                  "holes_before": rep.holes_before}))
"""


def _run(code: str, *args) -> dict:
    p = subprocess.run([sys.executable, "-c", code, *map(str, args)], capture_output=True, text=True)
    if p.returncode != 0:
        sys.exit(f"bench/mesh.py: child failed:\n{p.stderr[-2000:]}")
    lines = p.stdout.strip().splitlines()
    return json.loads(lines[-1]) if lines else {}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=3)
    a = ap.parse_args()
    import pymeshlab

    samples = Path(pymeshlab.__file__).parent / "tests" / "sample_meshes"
    rows, raw = [], {}
    with tempfile.TemporaryDirectory() as d:
        scan = Path(d) / "scan.ply"
        _run(SYNTHETIC, scan)
        inputs = [("procedural citrus scan with artefacts", scan, "auto"),
                  ("real: pymeshlab rangemaps/face000.ply", samples / "rangemaps" / "face000.ply", "auto"),
                  ("real: pymeshlab bunny.obj", samples / "bunny.obj", "cm")]
        for r in range(a.runs):  # inputs interleaved run by run
            for name, path, units in inputs:
                raw.setdefault(name, []).append(_run(PREPARE, path, Path(d) / f"models_{r}", units))
    for name, _, _ in inputs:
        runs = raw[name]
        s, m = spread([x["prepare_s"] for x in runs]), spread([x["peak_rss_mb"] for x in runs])
        x = runs[0]
        rows.append({"input": name, "faces_in": x["faces_in"], "faces_out": x["faces_out"], "units": x["units"],
                     "runs": s["runs"], "min_s": s["min"], "median_s": s["median"], "max_s": s["max"],
                     "peak_rss_mb_median": m["median"], "rss_before_mb": x["rss_before_mb"],
                     "watertight": x["watertight"], "fragments_removed": x["components_removed"],
                     "holes_closed": f"{x['holes_closed']}/{x['holes_before']}"})
    report("mesh", rows, meta={"runs": raw})


if __name__ == "__main__":
    main()
