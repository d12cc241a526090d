"""BOP model PLY files: writing, and strict reading as the BOP toolkit's ``load_ply`` does.

A BOP model PLY: triangles only, vertex properties ``x y z nx ny nz red green blue`` (float / uchar),
face list ``vertex_indices`` (uchar count, int index), ASCII by default or binary little-endian.
Coordinates in millimetres. Tolerant reading of arbitrary scans (n-gons, OBJ, STL) is mesh/io.py's.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hwangmod.core.atomic import write_bytes_atomic
from hwangmod.core.errors import MeshError


@dataclass
class MeshData:
    """Plain triangle mesh: vertices (N,3) float64, faces (M,3) int64, colors (N,3) uint8 or None."""

    vertices: np.ndarray
    faces: np.ndarray
    colors: np.ndarray | None = None
    normals: np.ndarray | None = None

    @property
    def n_vertices(self) -> int:
        return len(self.vertices)

    @property
    def n_faces(self) -> int:
        return len(self.faces)


def _header(n_v, n_f, fmt, comments=()):
    lines = ["ply", f"format {fmt} 1.0"]
    lines += [f"comment {c}" for c in comments]
    lines += [f"element vertex {n_v}"]
    lines += [f"property float {p}" for p in ("x", "y", "z", "nx", "ny", "nz")]
    lines += [f"property uchar {p}" for p in ("red", "green", "blue")]
    lines += [f"element face {n_f}", "property list uchar int vertex_indices", "end_header"]
    return ("\n".join(lines) + "\n").encode("ascii")


def write_bop_ply(path, mesh: MeshData, binary: bool = False, comments=("created by hwangmod",)) -> None:
    """Write a BOP model PLY (triangles, normals, colours). Normals are computed if missing."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    v = np.asarray(mesh.vertices, np.float32)
    f = np.asarray(mesh.faces, np.int32)
    n = mesh.normals if mesh.normals is not None else vertex_normals(mesh.vertices, mesh.faces)
    n = np.asarray(n, np.float32)
    c = mesh.colors if mesh.colors is not None else np.full((len(v), 3), 200, np.uint8)
    c = np.asarray(c, np.uint8)
    if binary:
        vdt = np.dtype([("p", "<f4", 6), ("c", "u1", 3)])
        va = np.empty(len(v), vdt)
        va["p"] = np.hstack([v, n])
        va["c"] = c
        fdt = np.dtype([("n", "u1"), ("i", "<i4", 3)])
        fa = np.empty(len(f), fdt)
        fa["n"] = 3
        fa["i"] = f
        data = _header(len(v), len(f), "binary_little_endian", comments) + va.tobytes() + fa.tobytes()
    else:
        vt = "\n".join(
            f"{a:.6g} {b:.6g} {cc:.6g} {d:.6g} {e:.6g} {g:.6g} {r} {gg} {bb}"
            for (a, b, cc, d, e, g), (r, gg, bb) in zip(np.hstack([v, n]).tolist(), c.tolist())
        )
        ft = "\n".join(f"3 {i} {j} {k}" for i, j, k in f.tolist())
        data = _header(len(v), len(f), "ascii", comments) + (vt + "\n" + ft + "\n").encode("ascii")
    write_bytes_atomic(path, data)


_PLY_TYPES = {"float": "f4", "double": "f8", "int": "i4", "uint": "u4", "uchar": "u1", "char": "i1",
              "float32": "f4", "float64": "f8", "int32": "i4", "uint32": "u4", "uint8": "u1", "int8": "i1",
              "short": "i2", "ushort": "u2", "int16": "i2", "uint16": "u2"}
TOOLKIT_TYPES = {"float", "double", "int", "uint", "uchar"}


def read_ply_strict(path, toolkit_types: bool = True) -> MeshData:
    """A strict triangle-only PLY reader with the BOP toolkit's rules (``load_ply``).

    Raises MeshError for non-triangular faces, and (``toolkit_types``) for property types the toolkit's
    binary reader does not know. Returns vertices, faces, colours and normals when present.
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise MeshError("file not found", path) from None
    end = raw.find(b"end_header")
    if not raw.startswith(b"ply") or end < 0:
        raise MeshError("not a PLY file (no 'ply' magic or 'end_header')", path)
    body_start = raw.index(b"\n", end) + 1
    header = raw[:end].decode("ascii", "replace").splitlines()
    fmt, elems = None, []
    for line in header:
        tok = line.split()
        if not tok:
            continue
        if tok[0] == "format":
            fmt = tok[1]
        elif tok[0] == "element":
            elems.append([tok[1], int(tok[2]), []])
        elif tok[0] == "property":
            if not elems:
                raise MeshError("property before element", path)
            types = tok[1:-1]
            if toolkit_types and fmt != "ascii" and any(t not in TOOLKIT_TYPES and t != "list" for t in types):
                raise MeshError(f"property type {' '.join(types)} not readable by the BOP toolkit", path)
            elems[-1][2].append((tok[-1], types))
    if fmt not in ("ascii", "binary_little_endian"):
        raise MeshError(f"unsupported PLY format {fmt}", path)
    data = {}
    if fmt == "ascii":
        tokens = raw[body_start:].split()
        pos = 0
        for name, count, props in elems:
            if name == "face":
                rows = []
                for _ in range(count):
                    k = int(tokens[pos])
                    if k != 3:
                        raise MeshError("only triangular faces are supported (BOP toolkit load_ply)", path)
                    rows.append([int(x) for x in tokens[pos + 1 : pos + 4]])
                    pos += 4 + sum(0 for _ in props[1:])
                data[name] = np.array(rows, np.int64).reshape(-1, 3)
            else:
                n = len(props)
                vals = np.array(tokens[pos : pos + n * count], np.float64).reshape(count, n)
                pos += n * count
                data[name] = {p[0]: vals[:, i] for i, p in enumerate(props)}
    else:
        off = body_start
        for name, count, props in elems:
            if name == "face":
                lp = props[0][1]
                if lp[0] != "list" or len(props) != 1:
                    raise MeshError("face element must be a single vertex_indices list", path)
                dt = np.dtype([("n", _PLY_TYPES[lp[1]]), ("i", "<" + _PLY_TYPES[lp[2]], 3)])
                arr = np.frombuffer(raw, dt, count, off)
                if np.any(arr["n"] != 3):
                    raise MeshError("only triangular faces are supported (BOP toolkit load_ply)", path)
                data[name] = arr["i"].astype(np.int64)
                off += dt.itemsize * count
            else:
                dt = np.dtype([(p[0], "<" + _PLY_TYPES[p[1][0]]) for p in props])
                if off + dt.itemsize * count > len(raw):
                    raise MeshError("file is truncated", path)
                arr = np.frombuffer(raw, dt, count, off)
                off += dt.itemsize * count
                data[name] = {p[0]: arr[p[0]].astype(np.float64) for p in props}
    try:
        vd = data["vertex"]
        v = np.stack([vd["x"], vd["y"], vd["z"]], 1)
        f = data["face"]
    except KeyError as exc:
        raise MeshError(f"missing {exc}", path) from None
    colors = np.stack([vd[k] for k in ("red", "green", "blue")], 1).astype(np.uint8) if "red" in vd else None
    normals = np.stack([vd[k] for k in ("nx", "ny", "nz")], 1) if "nx" in vd else None
    return MeshData(v, f, colors, normals)


def vertex_normals(vertices, faces) -> np.ndarray:
    """Area-weighted unit vertex normals."""
    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces, np.int64)
    fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    n = np.zeros_like(v)
    for k in range(3):
        np.add.at(n, f[:, k], fn)
    norm = np.linalg.norm(n, axis=1, keepdims=True)
    return n / np.where(norm > 0, norm, 1.0)
