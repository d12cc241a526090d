"""``hwangmod mesh prepare|citrus|leaf|branch`` (thin: parse -> library -> print -> exit code).

Output meshes are BOP PLYs in mm (``--scan-artifacts`` writes a raw-scan look-alike in metres).
Imports at module level stay light (argparse, errors, layout names); pymeshlab and scipy load in the
run function, so ``hwangmod --help`` stays fast.
"""

from __future__ import annotations

from pathlib import Path

from hwangmod.bop.layout import MODEL_KINDS
from hwangmod.errors import HwangmodError, MeshError

_MODELS = MODEL_KINDS[0]


def add_parser(sub) -> None:
    """Register ``mesh`` and its verbs on the top-level subparsers ``sub``."""
    p = sub.add_parser("mesh", help="prepare scanned meshes; generate citrus, leaves, branches")
    ms = p.add_subparsers(dest="mesh_cmd", metavar="{prepare,citrus,leaf,branch}", required=True)
    pp = ms.add_parser("prepare", help="raw scan (PLY/OBJ/STL) -> clean BOP model + models_info")
    pp.add_argument("input")
    pp.add_argument("--obj-id", type=int, default=1)
    pp.add_argument("--out", default=_MODELS, help=f"{_MODELS} folder (default: ./{_MODELS})")
    pp.add_argument("--target-faces", type=int, default=5000)
    pp.add_argument("--units", choices=["auto", "m", "cm", "mm"], default="auto")
    pp.add_argument("--align", choices=["pca", "none"], default="pca")
    pp.add_argument("--binary", action="store_true", help="binary PLY (default ASCII)")
    pc = ms.add_parser("citrus", help="procedural citrus fruit")
    pc.add_argument("output")
    pc.add_argument("--ripeness", default="ripe", help="ripe | unripe | a number 0 (green) .. 1 (orange)")
    pc.add_argument("--seed", type=int, default=0)
    pc.add_argument("--scan-artifacts", action="store_true", help="make it look like a raw scan")
    for name, helptext in (("leaf", "procedural citrus leaf"), ("branch", "procedural branch segment")):
        q = ms.add_parser(name, help=helptext)
        q.add_argument("output")
        q.add_argument("--seed", type=int, default=0)
    p.set_defaults(func=run)


def _out(path) -> Path:
    p = Path(path)
    if p.suffix.lower() != ".ply":
        raise HwangmodError("output must be a .ply file", p)
    if not p.parent.exists():
        raise HwangmodError("output folder does not exist", p.parent)
    return p


def run(args) -> int:
    """Run one ``mesh`` verb; returns the exit code (0)."""
    if args.mesh_cmd == "prepare":
        from hwangmod.mesh.prepare import prepare

        rep = prepare(args.input, obj_id=args.obj_id, out_dir=args.out, target_faces=args.target_faces,
                      units=args.units, align=args.align, binary=args.binary)
        print("\n".join(rep.lines()))
        return 0
    from hwangmod.bop.ply import write_bop_ply
    from hwangmod.mesh import procedural

    if args.mesh_cmd == "citrus":
        out = _out(args.output)
        try:
            r = procedural.parse_ripeness(args.ripeness)
        except ValueError as exc:
            raise MeshError(str(exc)) from None
        mesh = procedural.citrus_scan(r, args.seed) if args.scan_artifacts else procedural.citrus(r, args.seed)
        write_bop_ply(out, mesh, binary=args.scan_artifacts)
        print(f"wrote {out}: {mesh.n_faces} faces, ripeness {r:g}{' (raw scan, metres)' if args.scan_artifacts else ''}")
        return 0
    mesh = procedural.leaf(args.seed) if args.mesh_cmd == "leaf" else procedural.branch(args.seed)
    out = _out(args.output)
    write_bop_ply(out, mesh)
    print(f"wrote {out}: {mesh.n_faces} faces")
    return 0
