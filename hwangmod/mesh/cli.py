"""``hwangmod mesh ...`` verbs (thin: parse -> library -> print)."""

from __future__ import annotations

from pathlib import Path

from hwangmod.bop.ply import write_bop_ply
from hwangmod.errors import HwangmodError, MeshError
from hwangmod.mesh import procedural


def _out(path) -> Path:
    p = Path(path)
    if p.suffix.lower() != ".ply":
        raise HwangmodError("output must be a .ply file", p)
    if not p.parent.exists():
        raise HwangmodError("output folder does not exist", p.parent)
    return p


def run(args) -> int:
    if args.mesh_cmd == "prepare":
        from hwangmod.mesh.prepare import prepare

        rep = prepare(args.input, obj_id=args.obj_id, out_dir=args.out, target_faces=args.target_faces,
                      units=args.units, align=args.align, binary=args.binary)
        print("\n".join(rep.lines()))
        return 0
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
