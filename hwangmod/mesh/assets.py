"""The default meshes the renderer uses out of the box (``meshes/``), regenerated deterministically.

meshes/raw/ripe_scan.ply, unripe_scan.ply   raw-looking scans from the generator (binary, metres)
meshes/occluders/leaf_00.ply ... branch_00.ply  procedural occluders (mm)

meshes/ is laid out like a BOP dataset root: its model folders (``DatasetLayout(meshes).models_dir()`` and
the evaluation models beside it) hold those scans after ``prepare`` (obj 1 = ripe, 2 = unripe, mm).

meshes/sizes/ is a second such root with several sizes per class (:func:`build_sizes`): the two models
scaled by :data:`SIZE_SCALES` (real fruit vary by about +-15 %), obj 2k+1 ripe and 2k+2 unripe for scale
k, so obj 1 and 2 stay the unscaled models; ``sizes/models/classes.json`` maps every obj_id to its class.
"""

from __future__ import annotations

from pathlib import Path

from hwangmod.bop.jsonio import load_models_info, save_json, save_models_info
from hwangmod.bop.layout import CLASSES_JSON, MODEL_KINDS, DatasetLayout
from hwangmod.bop.ply import MeshData, read_ply_strict, write_bop_ply
from hwangmod.core.classes import CLASS_NAMES, RIPE, UNRIPE
from hwangmod.mesh import procedural

N_LEAVES = 4
N_BRANCHES = 2
SIZE_SCALES = (1.0, 0.87, 1.15)  # meshes/sizes: scale k gives obj 2k+1 (ripe) and 2k+2 (unripe)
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
    out += build_sizes(root)
    return out


def build_sizes(root="meshes", scales=SIZE_SCALES, sizes_dir: str = "sizes") -> list[str]:
    """``<root>/<sizes_dir>/`` (models/, models_eval/, models/classes.json) from ``<root>``'s two models,
    scaled about their centre (mm); models_info recomputed from the scaled vertices."""
    from hwangmod.mesh.info import model_info

    src, dst = DatasetLayout(root), DatasetLayout(Path(root) / sizes_dir)
    out, classes = [], {}
    for kind in MODEL_KINDS:
        info_src = load_models_info(src.models_info(kind))
        info = {}
        dst.models_dir(kind).mkdir(parents=True, exist_ok=True)
        for k, s in enumerate(scales):
            for base in (RIPE, UNRIPE):
                o = 2 * k + base
                m = read_ply_strict(src.model(base, kind), toolkit_types=False)
                scaled = MeshData(m.vertices * float(s), m.faces, m.colors, m.normals)
                write_bop_ply(dst.model(o, kind), scaled)
                info[o] = model_info(scaled.vertices, symmetric_z="symmetries_continuous" in info_src[base])
                classes[o] = CLASS_NAMES[base]
                out.append(str(dst.model(o, kind)))
        save_models_info(dst.models_info(kind), info)
        out.append(str(dst.models_info(kind)))
    p = dst.models_dir() / CLASSES_JSON
    save_json(p, {o: classes[o] for o in sorted(classes)})
    return out + [str(p)]
