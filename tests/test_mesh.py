"""hwangmod mesh: prepare on scans with known artefacts, procedural meshes, strict PLY, bad input,
concurrent writers of one model file."""

import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pymeshlab
import pytest
import trimesh
from scipy.spatial.distance import pdist

from hwangmod.bop.jsonio import load_models_info, save_models_info
from hwangmod.bop.ply import MeshData, read_ply_strict, write_bop_ply
from hwangmod.cli import main
from hwangmod.core.errors import MeshError
from hwangmod.mesh import procedural
from hwangmod.mesh.prepare import prepare

SAMPLES = Path(pymeshlab.__file__).parent / "tests" / "sample_meshes"


def _welded(mesh):
    """A trimesh of ``mesh`` with exactly coincident vertices merged (what the scan's duplicates are)."""
    u, inv = np.unique(np.asarray(mesh.vertices), axis=0, return_inverse=True)
    return trimesh.Trimesh(u, inv.reshape(-1)[np.asarray(mesh.faces)], process=False)


def _components_and_loops(mesh):
    """(connected components, boundary loops) counted by trimesh, independently of prepare's counters."""
    t = _welded(mesh)
    return len(t.split(only_watertight=False)), len(t.outline().entities) if not t.is_watertight else 0


@pytest.fixture(scope="module")
def scan(tmp_path_factory):
    d = tmp_path_factory.mktemp("scan")
    p = d / "scan.ply"
    raw = procedural.citrus_scan("ripe", seed=5, subdivisions=6)
    write_bop_ply(p, raw, binary=True)
    rep = prepare(p, obj_id=1, out_dir=d / "models", target_faces=3000)
    return d, rep, raw


def test_prepare_repairs_known_artefacts(scan):
    d, rep, raw = scan
    assert rep.units == "m" and rep.units_auto and rep.scale_to_mm == 1000
    components, loops = _components_and_loops(raw)
    assert components == 5  # the fruit and the generator's 4 floating fragments
    assert rep.components_removed == components - 1
    assert loops >= 1 and rep.holes_before == loops and rep.holes_closed == loops
    assert (rep.faces_before, rep.vertices_before) == (raw.n_faces, len(raw.vertices))
    assert rep.watertight and rep.faces_after <= 3000
    m = read_ply_strict(d / "models" / "obj_000001.ply")  # strict triangle-only reader, toolkit types
    centre = (m.vertices.min(0) + m.vertices.max(0)) / 2
    assert np.abs(centre).max() < 0.1  # origin at the bbox centre within 0.1 mm
    ext = m.vertices.max(0) - m.vertices.min(0)
    assert 40 < ext.max() < 100 and ext[2] == pytest.approx(ext.min())  # mm, shortest axis on Z
    assert m.colors is not None and m.colors[:, 0].mean() > m.colors[:, 2].mean() + 50  # orange kept
    assert m.normals is not None and np.allclose(np.linalg.norm(m.normals, axis=1), 1, atol=1e-3)
    info = load_models_info(d / "models" / "models_info.json")[1]
    assert info["diameter"] == pytest.approx(pdist(m.vertices).max(), abs=1e-3)  # brute force
    assert info["min_x"] == pytest.approx(m.vertices[:, 0].min(), abs=1e-3)
    assert info["symmetries_continuous"][0]["axis"].tolist() == [0, 0, 1]
    t = trimesh.load(d / "models" / "obj_000001.ply", process=False)
    assert len(t.faces) == rep.faces_after and len(t.vertices) == rep.vertices_after
    assert t.is_watertight and rep.diameter_mm == pytest.approx(pdist(m.vertices).max(), abs=1e-3)
    ev = read_ply_strict(d / "models_eval" / "obj_000001.ply")
    edges = np.linalg.norm(ev.vertices[ev.faces[:, 0]] - ev.vertices[ev.faces[:, 1]], axis=1)
    assert edges.std() / edges.mean() < 0.5  # uniformly resampled
    assert (d / "models_eval" / "models_info.json").exists()


def test_prepare_is_idempotent(scan, tmp_path):
    d, rep, _ = scan
    rep2 = prepare(d / "models" / "obj_000001.ply", obj_id=1, out_dir=tmp_path / "models", target_faces=3000)
    assert rep2.units == "mm" and rep2.faces_after == rep.faces_after and rep2.components_removed == 0
    a = read_ply_strict(d / "models" / "obj_000001.ply").vertices
    b = read_ply_strict(tmp_path / "models" / "obj_000001.ply").vertices
    np.testing.assert_allclose(a, b, atol=0.01)


def test_prepare_real_scanned_bunny_and_texture(tmp_path):
    # the Stanford bunny (a real range scan, 0.63 units across): no plausible fruit size in any unit
    with pytest.raises(MeshError, match="cannot detect units"):
        prepare(SAMPLES / "bunny.obj", out_dir=tmp_path / "models")
    rep = prepare(SAMPLES / "bunny.obj", obj_id=3, out_dir=tmp_path / "models", target_faces=2000, units="cm",
                  symmetric_z=False)
    assert rep.units == "cm" and not rep.units_auto and rep.scale_to_mm == 10 and rep.faces_after <= 2000
    raw = trimesh.load(SAMPLES / "bunny.obj", force="mesh", process=False)
    components, loops = _components_and_loops(raw)
    assert (components, loops) == (1, 0)  # the sample bunny is one closed surface: nothing to remove or close
    assert (rep.components_removed, rep.holes_before, rep.holes_closed) == (0, 0, 0)
    assert (rep.faces_before, rep.vertices_before) == (len(raw.faces), len(raw.vertices))
    info = load_models_info(tmp_path / "models" / "models_info.json")[3]
    assert "symmetries_continuous" not in info
    # cm -> mm: the model's diameter is the scan's (brute force over its hull) x 10, up to what decimation moves
    scan_diam_mm = 10 * pdist(np.asarray(raw.convex_hull.vertices)).max()
    assert info["diameter"] == pytest.approx(scan_diam_mm, rel=0.005)
    rep = prepare(SAMPLES / "bunny10k_textured.obj", obj_id=4, out_dir=tmp_path / "models", units="cm")
    m = read_ply_strict(tmp_path / "models" / "obj_000004.ply")
    assert not rep.units_auto and m.colors.std() > 5  # texture became vertex colours
    assert set(load_models_info(tmp_path / "models" / "models_info.json")) == {3, 4}


@pytest.fixture(scope="module")
def range_scan(tmp_path_factory):
    """face000.ply from the pymeshlab wheel: one range map of a real face scan (mm, 166k faces, many pieces,
    holes, open at the back as a single view is), prepared to a 5k-face model."""
    src = SAMPLES / "rangemaps" / "face000.ply"
    d = tmp_path_factory.mktemp("face")
    rep = prepare(src, obj_id=5, out_dir=d / "models", target_faces=5000, symmetric_z=False)
    raw = trimesh.load(src, force="mesh", process=False)
    model = trimesh.load(d / "models" / "obj_000005.ply", force="mesh", process=False)
    return rep, raw, model, load_models_info(d / "models" / "models_info.json")[5]


def test_prepare_real_range_scan(range_scan):
    rep, raw, model, info = range_scan
    assert (rep.faces_before, rep.vertices_before) == (len(raw.faces), len(raw.vertices))
    # units: a face is 13-19 cm across, which only mm makes a plausible size: auto-detected, kept x1
    assert rep.units == "mm" and rep.units_auto and rep.scale_to_mm == 1
    # triangles only, within the budget (trimesh reads the file, not hwangmod's reader)
    assert model.faces.shape[1] == 3 and len(model.faces) <= 5000 and len(model.faces) == rep.faces_after
    # the scan is open at the back: every other hole is closed, its rim stays; trimesh counts the loops
    raw_pieces = _welded(raw).split(only_watertight=False)
    raw_main = max(raw_pieces, key=lambda p: len(p.faces))
    assert len(raw_pieces) > 10 and len(raw_main.outline().entities) > 10  # really a messy scan
    welded = _welded(model)
    assert welded.is_watertight == rep.watertight is False
    assert len(welded.outline().entities) == 1
    # diameter: brute force over the model's vertices (the BOP definition), and against the scan's main
    # piece in the scan's own unit (mm): decimation may only shave a little off
    v = np.asarray(model.vertices)
    assert info["diameter"] == pytest.approx(pdist(v).max(), abs=1e-3)  # the PLY holds float32 (mm)
    assert info["diameter"] == pytest.approx(pdist(np.asarray(raw_main.convex_hull.vertices)).max(), rel=0.01)
    assert np.abs((v.min(0) + v.max(0)) / 2).max() < 1e-3  # origin at the bbox centre
    assert "symmetries_continuous" not in info


@pytest.mark.xfail(strict=True, reason="known: decimation of this open scan splits off small closed pieces "
                   "(4 tetrahedra and a 188-face piece) that prepare does not remove again")
def test_prepare_real_range_scan_leaves_one_piece(range_scan):
    _, _, model, _ = range_scan
    assert len(_welded(model).split(only_watertight=False)) == 1


def test_units_explicit_and_ngon_ascii(tmp_path):
    # ASCII PLY with quads, in cm: a 7 cm cube
    v = np.array([[x, y, z] for x in (0, 7) for y in (0, 7) for z in (0, 7)], float)
    quads = [[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4], [1, 5, 7, 3]]
    txt = "ply\nformat ascii 1.0\nelement vertex 8\nproperty float x\nproperty float y\nproperty float z\n"
    txt += "element face 6\nproperty list uchar int vertex_indices\nend_header\n"
    txt += "\n".join(" ".join(map(str, p)) for p in v) + "\n" + "\n".join("4 " + " ".join(map(str, q)) for q in quads) + "\n"
    (tmp_path / "cube.ply").write_text(txt)
    rep = prepare(tmp_path / "cube.ply", out_dir=tmp_path / "models", units="cm", align="none")
    m = read_ply_strict(tmp_path / "models" / "obj_000001.ply")
    assert rep.faces_after == 12 and rep.watertight
    np.testing.assert_allclose(m.vertices.max(0), [35, 35, 35], atol=1e-4)
    with pytest.raises(MeshError, match="only triangular"):
        read_ply_strict(tmp_path / "cube.ply")


def test_procedural_citrus_is_plausible():
    for ripeness, seed in (("ripe", 0), ("unripe", 1), (0.5, 2)):
        m = procedural.citrus(ripeness, seed)
        ext = m.vertices.max(0) - m.vertices.min(0)
        assert 45 < ext.max() < 92 and ext[2] < ext[:2].min()  # oblate, stem axis Z
        assert trimesh.Trimesh(m.vertices, m.faces).is_watertight
    ripe, unripe = procedural.citrus("ripe", 0), procedural.citrus("unripe", 0)
    assert ripe.colors[:, 0].mean() > ripe.colors[:, 1].mean()  # orange: more red than green
    assert unripe.colors[:, 1].mean() > unripe.colors[:, 0].mean()  # green
    a, b = procedural.citrus("ripe", 3), procedural.citrus("ripe", 3)
    np.testing.assert_array_equal(a.vertices, b.vertices)
    assert not np.array_equal(a.vertices, procedural.citrus("ripe", 4).vertices)
    scan = procedural.citrus_scan("ripe", 0)
    assert scan.n_faces >= 200_000
    assert (scan.vertices.max(0) - scan.vertices.min(0)).max() < 0.2  # metres


def test_leaf_and_branch():
    leaf = procedural.leaf(0)
    ext = leaf.vertices.max(0) - leaf.vertices.min(0)
    assert 70 < ext[0] < 140 and 20 < ext[1] < 60 and leaf.vertices[:, 0].min() >= -2
    br = procedural.branch(0)
    assert trimesh.Trimesh(br.vertices, br.faces).is_watertight and br.vertices[:, 2].max() > 100


def test_mesh_cli_roundtrip(tmp_path, capsys):
    assert main(["mesh", "citrus", str(tmp_path / "c.ply"), "--ripeness", "0.3", "--seed", "2"]) == 0
    assert main(["mesh", "prepare", str(tmp_path / "c.ply"), "--out", str(tmp_path / "models"), "--binary"]) == 0
    out = capsys.readouterr().out
    assert "units       mm (auto-detected)" in out and "watertight  yes" in out
    assert read_ply_strict(tmp_path / "models" / "obj_000001.ply").n_faces <= 5000
    assert main(["mesh", "leaf", str(tmp_path / "l.ply")]) == 0 and main(["mesh", "branch", str(tmp_path / "b.ply")]) == 0


@pytest.mark.parametrize(
    "content, match",
    [
        (b"", "empty"),
        (b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nend_header\n0 0 0\n1 0 0\n0 1 0\n", "no faces"),
        (b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 nan\n1 0 0\n0 1 0\n3 0 1 2\n", "NaN"),
        (b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 2\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n0 0 0\n0 0 0\n3 0 1 2\n3 2 1 0\n", "degenerate"),
        (b"ply\nformat binary_little_endian 1.0\nelement vertex 100\nproperty float x\n", "cannot read|no faces"),
    ],
)
def test_prepare_bad_input_one_line_exit_2(tmp_path, capsys, content, match):
    p = tmp_path / "bad.ply"
    p.write_bytes(content)
    assert main(["mesh", "prepare", str(p), "--out", str(tmp_path / "models")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "bad.ply" in err
    import re

    assert re.search(match, err), err
    assert not (tmp_path / "models").exists()  # nothing written


def test_prepare_bad_options(tmp_path, capsys):
    write_bop_ply(tmp_path / "c.ply", procedural.citrus("ripe", 0, subdivisions=3))
    assert main(["mesh", "prepare", str(tmp_path / "c.ply"), "--target-faces", "3", "--out", str(tmp_path / "m")]) == 2
    assert "at least 4" in capsys.readouterr().err
    (tmp_path / "x.fbx").write_text("x")
    assert main(["mesh", "prepare", str(tmp_path / "x.fbx")]) == 2
    assert "unknown mesh format" in capsys.readouterr().err
    huge = MeshData(procedural.citrus("ripe", 0, subdivisions=3).vertices * 1e4, procedural.citrus("ripe", 0, 3).faces)
    write_bop_ply(tmp_path / "huge.ply", huge)
    assert main(["mesh", "prepare", str(tmp_path / "huge.ply"), "--out", str(tmp_path / "m")]) == 2
    assert "cannot detect units" in capsys.readouterr().err


_WRITER = r"""
import os, sys, time
from hwangmod.bop.jsonio import save_models_info
from hwangmod.bop.ply import write_bop_ply
from hwangmod.mesh import procedural
d, seed, n = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
mesh = procedural.citrus("ripe", seed, subdivisions=2)
open(f"{d}/.ready{seed}", "w").close()
while not os.path.exists(f"{d}/.go"):  # start together: the imports take longer than the writes
    time.sleep(0.001)
for _ in range(n):
    write_bop_ply(d + "/obj_000001.ply", mesh)
    save_models_info(d + "/models_info.json", {1: {"diameter": float(seed)}})
"""


@pytest.mark.slow
def test_two_processes_writing_one_model_never_collide(tmp_path):
    """Two prepares writing the same PLY and models_info at once: each write is atomic and the temporary
    names carry the pid, so neither writer fails and a reader only ever sees one writer's whole file."""
    names = ("obj_000001.ply", "models_info.json")
    whole = {n: set() for n in names}
    for seed in (1, 2):  # each writer's bytes, written alone
        ref = tmp_path / f"ref{seed}"
        write_bop_ply(ref / names[0], procedural.citrus("ripe", seed, subdivisions=2))
        save_models_info(ref / names[1], {1: {"diameter": float(seed)}})
        for n in names:
            whole[n].add((ref / n).read_bytes())
    assert all(len(v) == 2 for v in whole.values())
    d = tmp_path / "shared"
    d.mkdir()
    procs = [subprocess.Popen([sys.executable, "-c", _WRITER, str(d), str(seed), "40"], stderr=subprocess.PIPE)
             for seed in (1, 2)]
    ready = [d / ".ready1", d / ".ready2"]
    while not all(r.exists() for r in ready) and all(p.poll() is None for p in procs):
        time.sleep(0.01)
    for r in ready:
        r.unlink()
    (d / ".go").touch()
    reads = 0
    while any(p.poll() is None for p in procs):
        for n in names:
            try:
                data = (d / n).read_bytes()
            except FileNotFoundError:
                continue
            assert data in whole[n], f"a reader saw a partial or mixed {n}"
            reads += 1
    errs = [p.stderr.read().decode() for p in procs]
    assert [p.returncode for p in procs] == [0, 0], errs
    (d / ".go").unlink()
    assert reads > 0 and sorted(p.name for p in d.iterdir()) == sorted(names)  # no temporary file left
    assert all((d / n).read_bytes() in whole[n] for n in names)
