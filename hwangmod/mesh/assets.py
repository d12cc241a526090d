"""The default meshes the renderer uses out of the box (``meshes/``), regenerated deterministically.

meshes/raw/ripe_scan.ply, unripe_scan.ply   raw-looking scans from the generator (binary, metres)
meshes/occluders/leaf_00.ply ... branch_00.ply  procedural occluders (mm)

meshes/ is laid out like a BOP dataset root: its model folders (``DatasetLayout(meshes).models_dir()`` and
the evaluation models beside it) hold those scans after ``prepare`` (obj 1 = ripe, 2 = unripe, mm).
"""

from __future__ import annotations

from pathlib import Path

from hwangmod.bop.layout import DatasetLayout
from hwangmod.bop.ply import write_bop_ply
from hwangmod.classes import RIPE, UNRIPE
from hwangmod.mesh import procedural

N_LEAVES = 4
N_BRANCHES = 2
SCAN_SUBDIVISIONS = 6  # ~80k faces: small enough to commit; `hwangmod mesh citrus --scan-artifacts` uses 7


def build(root="meshes", target_faces: int = 5000) -> list[str]:
    from hwangmod.mesh.prepare import prepare

    root = Path(root)
    out = []
    for obj_id, name, ripeness, seed in ((RIPE, "ripe", 1.0, 11), (UNRIPE, "unripe", 0.0, 12)):
        scan = root / "raw" / f"{name}_scan.ply"
        write_bop_ply(scan, procedural.citrus_scan(ripeness, seed, subdivisions=SCAN_SUBDIVISIONS), binary=True)
        prepare(scan, obj_id=obj_id, out_dir=DatasetLayout(root).models_dir(), target_faces=target_faces)
        out.append(str(scan))
    for i in range(N_LEAVES):
        p = root / "occluders" / f"leaf_{i:02d}.ply"
        write_bop_ply(p, procedural.leaf(seed=100 + i))
        out.append(str(p))
    for i in range(N_BRANCHES):
        p = root / "occluders" / f"branch_{i:02d}.ply"
        write_bop_ply(p, procedural.branch(seed=200 + i))
        out.append(str(p))
    return out
