"""``hwangmod mesh prepare|citrus|leaf|branch`` (thin: parse -> library -> print -> exit code).

Output meshes are BOP PLYs in mm (``--scan-artifacts`` writes a raw-scan look-alike in metres).
Imports at module level stay light (argparse, errors, layout names); pymeshlab and scipy load in the
run function, so ``hwangmod --help`` stays fast.
"""

from __future__ import annotations

from pathlib import Path

from hwangmod.bop.layout import MODEL_KINDS
from hwangmod.core.errors import HwangmodError, MeshError

_MODELS, _EVAL = MODEL_KINDS[0], MODEL_KINDS[1]


def add_parser(sub) -> None:
    """Register ``mesh`` and its verbs on the top-level subparsers ``sub``."""
    p = sub.add_parser("mesh", help="prepare scanned meshes; generate citrus, leaves, branches")
    ms = p.add_subparsers(dest="mesh_cmd", metavar="{prepare,citrus,leaf,branch}", required=True)
    pp = ms.add_parser("prepare", help="raw scan (PLY/OBJ/STL) -> clean BOP model + models_info")
    pp.add_argument("input", help="the scan: PLY, OBJ or STL")
    pp.add_argument("--obj-id", type=int, default=1, help="BOP object id of the model (default 1 = ripe)")
    pp.add_argument("--out", default=".", metavar="DIR",
                    help=f"writes DIR/{_MODELS}/ and DIR/{_EVAL}/ (default: .); a DIR named {_MODELS} is the "
                         f"models folder itself, with {_EVAL}/ beside it (a BOP dataset's layout)")
    pp.add_argument("--target-faces", type=int, default=5000, help="face budget of the simplified model")
    pp.add_argument("--units", choices=["auto", "m", "cm", "mm"], default="auto",
                    help="the scan's units (auto: whichever makes the fruit 20-250 mm across)")
    pp.add_argument("--align", choices=["pca", "none"], default="pca",
                    help="pca: shortest principal axis along +Z; none: keep the scan's axes")
    pp.add_argument("--binary", action="store_true", help="binary PLY (default ASCII)")
    pc = ms.add_parser("citrus", help="procedural citrus fruit")
    pc.add_argument("output", help="the .ply to write")
    pc.add_argument("--ripeness", default="ripe", help="ripe | unripe | a number 0 (green) .. 1 (orange)")
    pc.add_argument("--seed", type=int, default=0, help="shape seed")
    pc.add_argument("--scan-artifacts", action="store_true", help="make it look like a raw scan")
    for name, helptext in (("leaf", "procedural citrus leaf"), ("branch", "procedural branch segment")):
        q = ms.add_parser(name, help=helptext)
        q.add_argument("output", help="the .ply to write")
        q.add_argument("--seed", type=int, default=0, help="shape seed")
    p.set_defaults(func=run)


def _out(path) -> Path:
    p = Path(path)
    if p.suffix.lower() != ".ply":
        raise HwangmodError("output must be a .ply file", p)
    if not p.parent.exists():
        raise HwangmodError("output folder does not exist", p.parent)
    return p


def prepare_dirs(out) -> tuple[Path, Path]:
    """(models folder, eval models folder) for ``--out``: both inside it, or, for a folder named models/,
    that folder and models_eval/ beside it."""
    out = Path(out)
    root = out.parent if out.name == _MODELS else out
    return root / _MODELS, root / _EVAL


def run(args) -> int:
    """Run one ``mesh`` verb; returns the exit code (0)."""
    if args.mesh_cmd == "prepare":
        from hwangmod.mesh.prepare import prepare

        models, evals = prepare_dirs(args.out)
        rep = prepare(args.input, obj_id=args.obj_id, out_dir=models, target_faces=args.target_faces,
                      units=args.units, align=args.align, binary=args.binary, eval_dir=evals)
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
        word = {1.0: "ripe", 0.0: "unripe"}.get(r)
        ripeness = f"{word} (ripeness {r:g})" if word else f"ripeness {r:g}"
        print(f"wrote {out}: {mesh.n_faces} faces, {ripeness}{' (raw scan, metres)' if args.scan_artifacts else ''}")
        return 0
    mesh = procedural.leaf(args.seed) if args.mesh_cmd == "leaf" else procedural.branch(args.seed)
    out = _out(args.output)
    write_bop_ply(out, mesh)
    print(f"wrote {out}: {mesh.n_faces} faces")
    return 0
