"""validate: image-file integrity, the cross-file camera check, split/root folder rules and the
expectations rebuilt independently of the writer (issue 15).

Every preset (volume, canopy, single, a sequence, a test split) rendered with the bpy-free raster engine
validates with 0 findings, ``--deep`` included. Each new rule gets a corruption checked through the CLI
(message, file, exit code 1 for errors / 0 for warnings only, no traceback). The writer's own rules are
then monkeypatched to wrong ones: the files it writes must be flagged, which a validator rebuilding its
expectations with the writer's code could not do. PNG integrity is judged against zlib and a
hand-assembled PNG; the decode plan against counting.
"""

import json
import shutil
import struct
import zlib

import cv2
import numpy as np
import pytest

from conftest import write_job
from hwangmod.bop import coco as bop_coco
from hwangmod.bop import images, targets, valid_poses
from hwangmod.cli import main
from hwangmod.farm.runner import render_job
from hwangmod.validate import coco as vcoco
from hwangmod.validate import files as vfiles
from hwangmod.validate import validate_dataset
from hwangmod.validate.runner import decode_plan
from hwangmod.validate.scene_json import camera_json_disagrees

# name: (scene preset, split, extra job text)
PRESETS = {
    "volume": ("volume", "train_pbr", ""),
    "canopy": ("canopy", "train_pbr", ""),
    "single": ("single", "train_pbr", ""),
    "sequence": ("canopy", "train_seq", '\n[sequence]\nenabled = true\ntrajectory = "row"\n'),
    "test": ("volume", "test", ""),
}


def _render(d, name, scene, split, extra=""):
    job = write_job(d, name, scenes=2, views=2, width=96, height=72, scene=scene, extra='engine = "raster"\n')
    job.write_text(job.read_text().replace("[job]\n", f'[job]\nsplit = "{split}"\n') + extra)
    render_job(job, progress=False)
    return d / f"out-{name}"


@pytest.fixture(scope="module")
def presets(tmp_path_factory):
    d = tmp_path_factory.mktemp("rules")
    return {name: _render(d, name, *spec) for name, spec in PRESETS.items()}


def _copy(presets, name, tmp_path):
    dst = tmp_path / name
    shutil.copytree(presets[name], dst)
    return dst


def _cli(capsys, ds, *opts):
    rc = main(["validate", str(ds), *opts])
    cap = capsys.readouterr()
    assert "Traceback" not in cap.out + cap.err
    return rc, cap.out.splitlines()


def _hits(lines, severity, file, message):
    return [ln for ln in lines if ln.startswith(severity) and f" {file}  " in ln and message in ln]


@pytest.mark.parametrize("name", list(PRESETS))
def test_every_preset_validates_clean(presets, capsys, name):
    ds = presets[name]
    rep = validate_dataset(ds, deep=True)
    assert rep.findings == [], [f.line() for f in rep.findings]
    assert rep.images_decoded == rep.images == 4 and rep.instances_checked > 0
    rc, lines = _cli(capsys, ds)
    assert rc == 0 and len(lines) == 1 and lines[0].startswith("0 errors, 0 warnings in 2 scenes, 4 images"), lines


# ---------------------------------------------------------------- PNG / JPEG integrity, against zlib


def _png(w, h, raw_rows: bytes, idat_cut: int = 0, bits: int = 8) -> bytes:
    """A greyscale PNG assembled here from its rows (filter byte + pixels), its zlib stream cut by
    ``idat_cut`` bytes but every chunk's CRC valid: a file whose *structure* is complete."""
    def chunk(tag, body):
        return struct.pack(">I", len(body)) + tag + body + struct.pack(">I", zlib.crc32(tag + body) & 0xFFFFFFFF)

    data = zlib.compress(raw_rows)
    data = data[: len(data) - idat_cut]
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, bits, 0, 0, 0, 0))
            + chunk(b"IDAT", data) + chunk(b"IEND", b""))


def test_png_integrity_against_zlib():
    rng = np.random.default_rng(5)
    w, h = 40, 30
    rows = b"".join(b"\x00" + rng.integers(0, 256, w, dtype=np.uint8).tobytes() for _ in range(h))
    good = _png(w, h, rows)
    assert vfiles.png_problem(good) is None
    assert cv2.imdecode(np.frombuffer(good, np.uint8), cv2.IMREAD_UNCHANGED).shape == (h, w)
    # what the project writes, 8- and 16-bit, passes too
    assert vfiles.png_problem(images.encode_png_gray(rng.integers(0, 60000, (h, w)).astype(np.uint16))) is None
    assert "incomplete" in vfiles.png_problem(_png(w, h, rows, idat_cut=9))
    assert "incomplete" in vfiles.png_problem(_png(w, h, rows[:-w]))  # one row short, zlib stream intact
    assert "row filter" in vfiles.png_problem(_png(w, h, b"\x07" + rows[1:]))
    flipped = bytearray(good)
    flipped[50] ^= 0x10  # inside the IDAT body: its CRC no longer matches
    assert "CRC error in chunk 'IDAT'" in vfiles.png_problem(bytes(flipped))
    for cut in (1, 12, len(good) // 2):
        assert "truncated" in vfiles.png_problem(good[:-cut])


def test_jpeg_integrity():
    y, x = np.mgrid[0:72, 0:96]
    rgb = np.dstack([x * 2, y * 3, x + y]).astype(np.uint8)
    ok, buf = cv2.imencode(".jpg", rgb, [cv2.IMWRITE_JPEG_QUALITY, 95])
    good = buf.tobytes()
    assert vfiles.jpeg_problem(good) is None and vfiles.jpeg_problem(good + b"\x00\x00") is None
    for cut in (1, 2, len(good) // 2):
        assert "end-of-image" in vfiles.jpeg_problem(good[:-cut])
    # the known limit (docs/validate.md): a body cut and re-terminated with EOI decodes in OpenCV and Pillow
    # alike (libjpeg only warns "premature end of data segment"), so no decoder-based check can see it
    reterminated = good[: len(good) // 2] + b"\xff\xd9"
    assert cv2.imdecode(np.frombuffer(reterminated, np.uint8), cv2.IMREAD_COLOR).shape == (72, 96, 3)
    assert vfiles.jpeg_problem(reterminated) is None
    assert "corrupt JPEG data" in vfiles.jpeg_problem(good[:2] + b"\xff\xd9")


def test_coco_decode_against_pycocotools_encoder():
    """decode_rle (column slab of an uncompressed RLE) against the whole mask, for the toolkit's RLE and
    pycocotools' own compressed encoding of random masks, empty and corner cases included."""
    from pycocotools import mask as mask_utils

    rng = np.random.default_rng(11)
    for _ in range(200):
        h, w = (int(v) for v in rng.integers(1, 30, 2))
        m = rng.random((h, w)) < rng.random() * 0.3
        m[0, 0] |= rng.random() < 0.2
        m[-1, -1] |= rng.random() < 0.2
        for seg in (bop_coco.binary_mask_to_rle(m), mask_utils.encode(np.asfortranarray(m.astype(np.uint8)))):
            c0, slab = vcoco.decode_rle(seg, (h, w))
            full = np.zeros((h, w), bool)
            full[:, c0 : c0 + slab.shape[1]] = slab
            assert np.array_equal(full, m)
    with pytest.raises(ValueError):
        vcoco.decode_rle({"counts": [5, 3], "size": [3, 3]}, (3, 3))  # 8 pixels, not 9


def test_decode_plan_spreads_over_scenes():
    for n_scenes, n in ((10, 32), (100, 32), (3, 2), (5, 0)):
        plan = decode_plan(list(range(n_scenes)), n, seed=1)
        counts = [plan.get(s, 0) for s in range(n_scenes)]
        assert sum(counts) == n and max(counts) - min(counts) <= 1
        assert plan == decode_plan(list(range(n_scenes)), n, seed=1)  # seeded: repeatable
    assert set(decode_plan([4, 9], -1).values()) == {-1}


# ---------------------------------------------------------------- corruption catalogue (CLI)


def _truncate(p, keep=0.6):
    b = p.read_bytes()
    p.write_bytes(b[: int(len(b) * keep)])


def c_truncated_jpeg(ds):
    _truncate(ds / "train_pbr/000000/rgb/000001.jpg")


def c_truncated_png_rgb(ds):
    _truncate(ds / "test/000001/rgb/000000.png")


def c_mask_crc(ds):
    p = ds / "train_pbr/000000/mask/000000_000000.png"
    b = bytearray(p.read_bytes())
    b[45] ^= 0x01  # inside the IDAT body
    p.write_bytes(bytes(b))


def c_depth_short_idat(ds):
    p = ds / "train_pbr/000001/depth/000000.png"
    d = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
    rows = b"".join(b"\x00" + r.astype(">u2").tobytes() for r in d[:-1])  # the last row missing
    p.write_bytes(_png(d.shape[1], d.shape[0], rows, bits=16))


def c_camera_json_k(ds):
    p = ds / "camera.json"
    cam = json.loads(p.read_text())
    cam.update(fx=cam["fx"] * 1.1, cx=cam["cx"] + 4)
    p.write_text(json.dumps(cam))


def c_non_numeric_folder(ds):
    (ds / "train_pbr/backup").mkdir()


def c_short_numeric_folder(ds):
    (ds / "train_pbr/12").mkdir()


def c_stray_split_file(ds):
    (ds / "train_pbr/notes.txt").write_text("x")


def c_stray_root_file(ds):
    (ds / "README.txt").write_text("x")


def c_stray_scene_entry(ds):
    (ds / "train_pbr/000000/rgb_old").mkdir()


def c_stray_image_dir_file(ds):
    (ds / "train_pbr/000001/mask_visib/Thumbs.db").write_bytes(b"x")


CATALOGUE = [
    # (corruption, preset, options, severity, file, message, exit code)
    (c_truncated_jpeg, "volume", (), "error", "train_pbr/000000/rgb/000001.jpg", "no JPEG end-of-image marker", 1),
    (c_truncated_png_rgb, "test", ("--decode-sample", "0"), "error", "test/000001/rgb/000000.png",
     "does not end with its IEND chunk", 1),
    (c_mask_crc, "volume", (), "error", "train_pbr/000000/mask/000000_000000.png",
     "CRC error in chunk 'IDAT' at byte 33 (full decode)", 1),
    (c_depth_short_idat, "volume", ("--deep",), "error", "train_pbr/000001/depth/000000.png",
     "image data incomplete", 1),
    (c_camera_json_k, "single", (), "warning", "camera.json", "all 4 images of the split use one cam_K", 0),
    (c_non_numeric_folder, "canopy", (), "error", "train_pbr/backup", "int()s every folder name", 1),
    (c_short_numeric_folder, "canopy", (), "error", "train_pbr/12", "looks for 000012/", 1),
    (c_stray_split_file, "canopy", (), "warning", "train_pbr/notes.txt", "stray file in a split folder", 0),
    (c_stray_root_file, "volume", (), "warning", "README.txt", "stray file at the dataset root", 0),
    (c_stray_scene_entry, "volume", (), "warning", "train_pbr/000000/rgb_old", "unknown entry in a scene folder", 0),
    (c_stray_image_dir_file, "volume", (), "warning", "train_pbr/000001/mask_visib/Thumbs.db", "stray file", 0),
]


@pytest.mark.parametrize("corrupt,preset,opts,severity,file,message,rc", CATALOGUE,
                         ids=[c[0].__name__[2:] for c in CATALOGUE])
def test_rule_catches_corruption(presets, tmp_path, capsys, corrupt, preset, opts, severity, file, message, rc):
    ds = _copy(presets, preset, tmp_path)
    corrupt(ds)
    got_rc, lines = _cli(capsys, ds, *opts)
    assert got_rc == rc, lines
    assert _hits(lines, severity, file, message), f"expected {severity} '{message}' on {file}; got:\n" + "\n".join(lines)


def test_camera_json_warning_states_both_and_replaces_per_image(presets, tmp_path, capsys):
    ds = _copy(presets, "single", tmp_path)
    cam = json.loads((ds / "camera.json").read_text())
    c_camera_json_k(ds)
    rc, lines = _cli(capsys, ds)
    assert rc == 0 and len(lines) == 2, lines  # one warning, the summary; no per-image "cam_K differs"
    assert f"fx {cam['fx'] * 1.1:g}" in lines[0] and f"fx {cam['fx']:g}" in lines[0]
    assert f"cx {cam['cx'] + 4:g}" in lines[0] and f"cx {cam['cx']:g}" in lines[0]
    # a split that used several cameras: no split-level warning (the per-image ones remain, test_validate.py)
    k1 = tuple(float(v) for v in np.eye(3).ravel())
    assert camera_json_disagrees({"K": np.eye(3) * 2}, {k1: 3}) is not None
    assert camera_json_disagrees({"K": np.eye(3) * 2}, {k1: 3, (2.0,) + k1[1:]: 1}) is None
    assert camera_json_disagrees({"K": np.eye(3)}, {k1: 3}) is None


def test_decode_sample_zero_skips_full_decode(presets, tmp_path, capsys):
    ds = _copy(presets, "volume", tmp_path)
    c_mask_crc(ds)
    rep = validate_dataset(ds, decode_sample=0)
    assert rep.images_decoded == 0 and not any("full decode" in f.message for f in rep.findings)
    rep = validate_dataset(ds, decode_sample=1)
    assert rep.images_decoded == 1
    assert main(["validate", str(ds), "--decode-sample", "-1"]) == 2


# ---------------------------------------------------------------- a wrong rule in the writer is caught


def test_wrong_writer_rules_are_flagged(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(valid_poses, "is_visible", lambda vf, t=0.0: vf > 0.5)  # right: > 0
    monkeypatch.setattr(targets, "TARGET_MIN_VISIB", 0.5)  # right: 0.1
    monkeypatch.setattr(bop_coco, "IGNORE_VISIB_FRACT", 0.5)  # right: 0.1
    monkeypatch.setattr(bop_coco, "coco_bbox", lambda m: [int(v) for v in np.r_[np.argwhere(m).min(0)[::-1], 0, 0]]
                        if m.any() else [0, 0, 0, 0])  # right: x, y, xmax - xmin + 1, ymax - ymin + 1
    orig_rle = bop_coco.binary_mask_to_rle

    def row_major(m):  # right: column-major (Fortran) order
        r = orig_rle(np.asarray(m).T)
        return {"counts": r["counts"], "size": list(np.shape(m))}

    monkeypatch.setattr(bop_coco, "binary_mask_to_rle", row_major)
    ds = _render(tmp_path, "wrong", "volume", "test")
    # the wrong rules stay patched while validating: a validator that rebuilt its expectations with the
    # writer's functions would now agree with the files
    info = {}
    for sd in sorted((ds / "test").glob("0*")):
        info[sd.name] = json.loads((sd / "scene_gt_info.json").read_text())
    vfs = [e["visib_fract"] for s in info.values() for lst in s.values() for e in lst]
    assert any(0.1 <= v < 0.5 for v in vfs) and any(0 < v <= 0.5 for v in vfs), "fixture lacks partly hidden fruit"
    rc, lines = _cli(capsys, ds)
    assert rc == 1
    for file, message in [("valid_poses.txt", "flags"), ("valid_poses_summary.json", "disagree with the scenes"),
                          ("test_targets_bop19.json", "instances with visib_fract >= 0.1"),
                          ("scene_gt_coco.json", "does not decode to mask_visib"),
                          ("scene_gt_coco.json", "(COCO w = xmax - xmin + 1)"),
                          ("scene_gt_coco.json", "ignore is")]:
        assert any(ln.startswith("error") and file in ln and message in ln for ln in lines), (file, message, lines)
