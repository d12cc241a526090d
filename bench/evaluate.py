"""Benchmark: pose errors for many instances with 1,000-point models (instances/s).

ADD, ADD-S (one KD-tree per model, all instances in one query) and MSSD with the toolkit's 315-step
continuous symmetry, both as the dense batch (all symmetries x all points) and as the exact bounded
search used by `hwangmod eval` (lower bound on 64 points, full evaluation only where it can win).
Each row is timed ``--runs`` times (3, in turn, same inputs): instances/s as min / median / max of the runs.
Run: .venv/bin/python bench/evaluate.py [--instances 10000] [--runs 3]
"""

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from _common import report, spread  # noqa: E402

REPO = Path(__file__).resolve().parents[1]

if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--instances", type=int, default=10000)
    ap.add_argument("--runs", type=int, default=3)
    a = ap.parse_args()
    from scipy.spatial.transform import Rotation

    from hwangmod.bop.dataset import load_models
    from hwangmod.evaluate import pose_error as pe

    infos, meshes = load_models(REPO / "meshes" / "models_eval", obj_ids=[1])
    m, info = meshes[1], infos[1]
    pts = m.vertices[np.unique(np.linspace(0, len(m.vertices) - 1, 1000).astype(int))]
    syms = pe.symmetry_transforms(info)
    sp = pe.sym_points(pts, syms)
    n = a.instances
    rng = np.random.default_rng(0)
    Rg = Rotation.random(n, random_state=1).as_matrix()
    tg = np.column_stack([rng.uniform(-100, 100, (n, 2)), rng.uniform(250, 900, n)])
    dR = Rotation.from_rotvec(rng.normal(size=(n, 3)) * np.radians(5)).as_matrix()
    Re = np.einsum("nij,njk->nik", dR, Rg)
    te = tg + rng.normal(size=(n, 3)) * 5
    rows = []

    def row(name, fn, count):
        rates = []
        for _ in range(a.runs):
            t = time.perf_counter()
            out = fn()
            rates.append(count / (time.perf_counter() - t))
        sp = spread(rates)
        rows.append({"error": name, "instances": count, "runs": sp["runs"], "min_instances_per_s": sp["min"],
                     "median_instances_per_s": sp["median"], "max_instances_per_s": sp["max"]})
        return out

    add = row("ADD (batch)", lambda: pe.add_batch(Re, te, Rg, tg, pts), n)
    adi = row("ADD-S (batch, KD-tree)", lambda: pe.adi_batch(Re, te, Rg, tg, pts), n)
    k = min(n, 500)
    dense = row(f"MSSD dense batch (315 syms x 1000 pts; first {k})", lambda: pe.mssd_batch(Re[:k], te[:k], Rg[:k], tg[:k], pts, syms), k)
    bounded = row("MSSD exact bounded search", lambda: np.array([pe.mssd(Re[i], te[i], Rg[i], tg[i], pts, syms, sp) for i in range(n)]), n)
    assert np.allclose(dense, bounded[:k])
    assert np.all(adi <= add + 1e-9)
    report("evaluate", rows)
