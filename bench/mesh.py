"""Benchmark: a 500k-face artefact-laden scan -> 5k-face BOP model (hwangmod mesh prepare).

Run: .venv/bin/python bench/mesh.py   (prints a table, writes bench/results/mesh.json)
"""

import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from _common import report  # noqa: E402

CHILD = r"""
import sys, time, json, resource
import numpy as np, fast_simplification
from hwangmod.mesh import procedural
from hwangmod.bop.ply import MeshData, write_bop_ply
from hwangmod.mesh.prepare import prepare
d = sys.argv[1]
clean = procedural.citrus("ripe", seed=1, subdivisions=8)  # 1.3M faces
v, f = fast_simplification.simplify(clean.vertices.astype("f4"), clean.faces.astype("i4"), 1 - 520_000 / clean.n_faces)
src = MeshData(np.asarray(v, float), np.asarray(f, "i8"), procedural.peel_rgb(1.0, len(v), np.zeros(len(v))))
scan = procedural.add_scan_artifacts(src, seed=1)
write_bop_ply(d + "/scan.ply", scan, binary=True)
r0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
t = time.perf_counter()
rep = prepare(d + "/scan.ply", out_dir=d + "/models", target_faces=5000)
dt = time.perf_counter() - t
print(json.dumps({"faces_in": rep.faces_before, "faces_out": rep.faces_after, "prepare_s": dt,
                  "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
                  "rss_before_mb": r0 / 1024, "watertight": rep.watertight}))
"""

if __name__ == "__main__":
    import json

    with tempfile.TemporaryDirectory() as d:
        out = subprocess.run([sys.executable, "-c", CHILD, d], capture_output=True, text=True, check=True).stdout
    row = json.loads(out.strip().splitlines()[-1])
    report("mesh", [row])
