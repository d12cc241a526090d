"""``hwangmod validate``: check any BOP dataset against every rule and list every finding.

A finding is ``severity  file  message`` (file relative to the dataset root). ``error`` = the dataset
breaks a BOP rule or its annotations disagree with its images; ``warning`` = legal but suspicious (a
per-image K that differs from camera.json, a stray file, an optional file missing). Exit codes: 0 clean
(no errors), 1 errors found, 2 the command could not run.

Checks (docs/validate.md lists each with an example): layout; JSON keys, types and ids; camera and pose
geometry (rotations, mm, in front of the camera, static world across views); image sizes and types;
gt_info recomputed from the masks and depth; projected model points inside the amodal mask; depth at
visible pixels against the model surface at the GT pose (mm tolerance); COCO RLE against mask_visib;
valid-poses files, split summary and test targets against gt_info; models against models_info.
Scenes are checked independently (``workers`` processes); only JSON-derived numbers are kept across scenes,
so memory does not grow with the dataset.
"""

from __future__ import annotations

import json
import os
import random
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import cv2
import numpy as np

from hwangmod.bop import coco as coco_mod
from hwangmod.bop import images, jsonio, layout, targets, valid_poses
from hwangmod.bop.gt_info import NO_BBOX
from hwangmod.errors import FormatError, HwangmodError, MeshError

ERROR, WARNING = "error", "warning"
PROJ_MIN_INSIDE = 0.98  # share of projected model points that must fall in the (1 px dilated) mask
PROJ_MIN_PIXELS = 30  # smaller masks are not judged by projection (a few pixels cannot say much)
PROJ_POINTS = 300  # model points projected per instance
DEPTH_POINTS = 600  # front-facing model points compared with the depth image per instance
STATIC_MM, STATIC_DEG = 1.0, 0.5  # tolerance of the static-world check across a scene's views
VISIB_TOL = 1e-6


@dataclass(frozen=True, order=True)
class Finding:
    file: str
    severity: str
    message: str

    def line(self) -> str:
        return f"{self.severity:<8} {self.file}  {self.message}"


@dataclass
class Report:
    root: str
    splits: list[str]
    findings: list[Finding] = field(default_factory=list)
    scenes: int = 0
    images: int = 0
    images_checked: int = 0
    instances_checked: int = 0
    seconds: float = 0.0

    @property
    def errors(self) -> int:
        return sum(f.severity == ERROR for f in self.findings)

    @property
    def warnings(self) -> int:
        return sum(f.severity == WARNING for f in self.findings)

    def summary_line(self) -> str:
        rate = self.images_checked / self.seconds if self.seconds > 0 else 0.0
        return (f"{self.errors} errors, {self.warnings} warnings in {self.scenes} scenes, {self.images} images "
                f"({self.images_checked} checked in {self.seconds:.1f} s, {rate:.0f} images/s) of "
                f"{', '.join(self.splits)}")

    def to_json(self) -> dict:
        d = {k: v for k, v in asdict(self).items() if k != "findings"}
        d.update(errors=self.errors, warnings=self.warnings, findings=[asdict(f) for f in self.findings])
        return d


class _Sink:
    """Collects findings with paths relative to the dataset root."""

    def __init__(self, root: Path):
        self.root, self.items = root, []

    def rel(self, path) -> str:
        try:
            return str(Path(path).relative_to(self.root))
        except ValueError:
            return str(path)

    def error(self, path, msg: str):
        self.items.append(Finding(self.rel(path), ERROR, msg))

    def warning(self, path, msg: str):
        self.items.append(Finding(self.rel(path), WARNING, msg))

    def format_error(self, exc: FormatError):
        msg = exc.message if not exc.key else f"{exc.key}: {exc.message}"
        self.error(exc.path or self.root, msg)


# ---------------------------------------------------------------- models


@dataclass
class ModelData:
    """What the image checks need of a model: points for projection, front-facing test and diameter."""

    points: np.ndarray  # (<=PROJ_POINTS, 3) mm
    depth_points: np.ndarray  # (<=DEPTH_POINTS, 3) mm
    depth_normals: np.ndarray
    diameter: float


def _subsample(n: int, k: int) -> np.ndarray:
    return np.unique(np.linspace(0, n - 1, min(n, k)).astype(int))


def check_models(root: Path, sink: _Sink) -> tuple[dict[int, dict], dict[int, ModelData]]:
    """models/ (required) and models_eval/ (optional): PLYs load as triangle meshes, models_info matches."""
    from hwangmod.bop.ply import read_ply_strict, vertex_normals
    from hwangmod.mesh.info import model_info

    dl = layout.DatasetLayout(root)
    infos, data = {}, {}
    for kind in ("models", "models_eval"):
        d = dl.models_dir(kind)
        if not d.is_dir():
            if kind == "models":
                sink.error(d, "models/ folder is missing")
            continue
        try:
            info = jsonio.load_models_info(dl.models_info(kind))
        except FormatError as exc:
            sink.format_error(exc)
            continue
        if kind == "models":
            infos = info
        listed = {layout.model_name(o) for o in info}
        for p in sorted(d.glob("*.ply")):
            if p.name not in listed:
                sink.warning(p, "model not listed in models_info.json")
        for o, rec in sorted(info.items()):
            p = dl.model(o, kind)
            try:
                m = read_ply_strict(p, toolkit_types=True)
            except MeshError as exc:
                sink.error(p, exc.message)
                continue
            if len(m.faces) == 0:
                sink.error(p, "model has no faces")
                continue
            ref = model_info(m.vertices)
            for k in ("diameter", "min_x", "min_y", "min_z", "size_x", "size_y", "size_z"):
                if abs(ref[k] - rec[k]) > max(0.01, 1e-4 * ref["diameter"]):
                    sink.error(dl.models_info(kind), f"obj {o}: {k} is {rec[k]:.4f} but the model gives {ref[k]:.4f} mm")
            if kind == "models":
                n = vertex_normals(m.vertices, m.faces) if m.normals is None else m.normals
                i, j = _subsample(len(m.vertices), PROJ_POINTS), _subsample(len(m.vertices), DEPTH_POINTS)
                data[o] = ModelData(m.vertices[i], m.vertices[j], n[j], ref["diameter"])
    return infos, data


# ---------------------------------------------------------------- per scene


@dataclass
class Context:
    root: Path
    camera: dict | None
    obj_ids: list[int]
    models: dict[int, ModelData]
    sample: int | None
    depth_tol: float
    min_visib_fract: float


@dataclass
class SceneResult:
    findings: list[Finding]
    images: int
    images_checked: int
    instances_checked: int
    visib: dict  # {im_id: [(obj_id, visib_fract)]} for split-level checks
    ok: bool


def _bbox_from_rect(r) -> list[int]:
    x, y, w, h = r
    return list(NO_BBOX) if w == 0 else [int(x), int(y), int(w - 1), int(h - 1)]


def _load_mask_u8(path: Path, sink: _Sink, size) -> np.ndarray | None:
    try:
        raw = np.frombuffer(path.read_bytes(), np.uint8)
    except OSError:
        sink.error(path, "mask file is missing")
        return None
    im = cv2.imdecode(raw, cv2.IMREAD_UNCHANGED) if raw.size else None
    if im is None:
        sink.error(path, "not a readable PNG (truncated or wrong format)")
        return None
    if im.dtype != np.uint8 or im.ndim != 2:
        sink.error(path, f"mask must be 8-bit single-channel, got {im.dtype} with shape {im.shape}")
        return None
    if size is not None and (im.shape[1], im.shape[0]) != size:
        sink.error(path, f"size {im.shape[1]}x{im.shape[0]} differs from camera.json {size[0]}x{size[1]}")
        return None
    return im


def _check_values(im: np.ndarray, rect, path, sink) -> None:
    x, y, w, h = rect
    crop = im[y : y + h, x : x + w]
    if w and np.count_nonzero(crop) != np.count_nonzero(crop == 255):
        sink.error(path, "mask values must be 0 or 255")


def _inside_dilated(mask: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Whether each pixel (u, v) or one of its 8 neighbours is set (u, v at least 1 px inside the image)."""
    hit = np.zeros(u.shape, bool)
    for dv in (-1, 0, 1):
        for du in (-1, 0, 1):
            hit |= mask[v + dv, u + du]
    return hit


def _rle_key(rle: dict) -> bytes:
    from pycocotools import mask as mask_utils

    h, w = rle["size"]
    return mask_utils.frPyObjects(rle, h, w)["counts"]


def _encode_key(mask_bool: np.ndarray) -> bytes:
    from pycocotools import mask as mask_utils

    return mask_utils.encode(np.asfortranarray(mask_bool.astype(np.uint8)))["counts"]


def _check_json_ids(sl, cams, sgt, info, sink) -> list[int]:
    ids_c, ids_g, ids_i = set(cams), set(sgt), set(info)
    for name, ids in (("scene_camera.json", ids_c), ("scene_gt_info.json", ids_i)):
        missing, extra = sorted(ids_g - ids), sorted(ids - ids_g)
        if missing:
            sink.error(sl.dir / name, f"image ids {_short(missing)} of scene_gt.json are missing")
        if extra:
            sink.error(sl.dir / name, f"image ids {_short(extra)} are not in scene_gt.json")
    common = sorted(ids_g & ids_c & ids_i)
    for im_id in common:
        if len(sgt[im_id]) != len(info[im_id]):
            sink.error(sl.scene_gt_info, f"image {im_id}: {len(info[im_id])} entries but scene_gt.json has {len(sgt[im_id])}")
    return [i for i in common if len(sgt[i]) == len(info[i])]


def _short(ids) -> str:
    ids = list(ids)
    return ", ".join(map(str, ids[:8])) + (f" (+{len(ids) - 8} more)" if len(ids) > 8 else "")


def _check_geometry(sl, im_ids, cams, sgt, info, ctx: Context, sink) -> None:
    from hwangmod.geometry import rotation_angle_deg

    cam = ctx.camera
    for im_id in im_ids:
        c = cams[im_id]
        K = c["cam_K"]
        where = f"image {im_id}"
        if not (K[0, 0] > 0 and K[1, 1] > 0 and K[0, 1] == 0 and K[1, 0] == 0 and np.allclose(K[2], [0, 0, 1])):
            sink.error(sl.scene_camera, f"{where}: cam_K is not a pinhole matrix [[fx,0,cx],[0,fy,cy],[0,0,1]]")
        elif cam is not None:
            W, H = cam["width"], cam["height"]
            if not (0 <= K[0, 2] <= W and 0 <= K[1, 2] <= H):
                sink.error(sl.scene_camera, f"{where}: principal point ({K[0, 2]:.1f}, {K[1, 2]:.1f}) outside the {W}x{H} image")
            if not np.allclose(K, cam["K"], rtol=1e-6, atol=1e-6):
                sink.warning(sl.scene_camera, f"{where}: cam_K differs from camera.json")
        if c["depth_scale"] <= 0:
            sink.error(sl.scene_camera, f"{where}: depth_scale must be positive, got {c['depth_scale']}")
        for gt_id, g in enumerate(sgt[im_id]):
            w = f"image {im_id} gt {gt_id}"
            R, t = g["cam_R_m2c"], g["cam_t_m2c"]
            det = float(np.linalg.det(R))
            if abs(det - 1) > 1e-4 or not np.allclose(R @ R.T, np.eye(3), atol=1e-4):
                sink.error(sl.scene_gt, f"{w}: cam_R_m2c is not a rotation (det {det:+.4f}, R Rᵀ ≠ I)")
            if g["obj_id"] not in ctx.obj_ids:
                sink.error(sl.scene_gt, f"{w}: obj_id {g['obj_id']} is not in models_info.json")
            if info[im_id][gt_id]["visib_fract"] <= 0:
                continue  # a hidden object may be anywhere, even behind the camera (all objects are listed)
            if t[2] <= 0:
                sink.error(sl.scene_gt, f"{w}: cam_t_m2c z = {t[2]:.3f} mm, behind the camera although visible")
            elif np.linalg.norm(t) < 10.0:
                sink.error(sl.scene_gt, f"{w}: cam_t_m2c = {np.round(t, 4).tolist()} is {np.linalg.norm(t):.3f} mm from "
                           "the camera (metres instead of mm?)")
    # static world: the model->world pose of each gt_id is the same in every view
    with_w2c = [i for i in im_ids if "cam_R_w2c" in cams[i]]
    if with_w2c and len(with_w2c) != len(im_ids):
        sink.error(sl.scene_camera, f"cam_R_w2c/cam_t_w2c given for {len(with_w2c)} of {len(im_ids)} images")
    ref = None
    for im_id in with_w2c:
        c = cams[im_id]
        Rw, tw = c["cam_R_w2c"], c["cam_t_w2c"]
        det = float(np.linalg.det(Rw))
        if abs(det - 1) > 1e-4 or not np.allclose(Rw @ Rw.T, np.eye(3), atol=1e-4):
            sink.error(sl.scene_camera, f"image {im_id}: cam_R_w2c is not a rotation (det {det:+.4f})")
            return
        poses = [(g["obj_id"], Rw.T @ g["cam_R_m2c"], Rw.T @ (g["cam_t_m2c"] - tw)) for g in sgt[im_id]]
        if ref is None:
            ref = (im_id, poses)
            continue
        if [p[0] for p in poses] != [p[0] for p in ref[1]]:
            continue  # different object lists: not comparable
        for gt_id, ((_, R1, t1), (_, R0, t0)) in enumerate(zip(poses, ref[1])):
            dt, da = float(np.linalg.norm(t1 - t0)), rotation_angle_deg(R1 @ R0.T)
            if dt > STATIC_MM or da > STATIC_DEG:
                sink.error(sl.scene_camera, f"image {im_id}: gt {gt_id} moves {dt:.1f} mm / {da:.1f}° in the world "
                           f"relative to image {ref[0]} (cam_R_w2c/cam_t_w2c inconsistent with cam_R_m2c/cam_t_m2c)")
                break


def _check_files(sl, im_ids, sgt, sink) -> set[int]:
    """Existence of every implied file and no stray look-alikes; returns image ids whose files are complete."""
    listing = {}
    for sub in ("rgb", "depth", "mask", "mask_visib"):
        d = sl.dir / sub
        listing[sub] = set(os.listdir(d)) if d.is_dir() else None
    complete = set(im_ids)
    if listing["depth"] is None:
        sink.error(sl.dir / "depth", "depth/ folder is missing")
    expected = {"rgb": set(), "depth": set(), "mask": set(), "mask_visib": set()}
    for im_id in im_ids:
        names = [layout.image_name(im_id, "jpg"), layout.image_name(im_id, "png")]
        if listing["rgb"] is None or not any(n in listing["rgb"] for n in names):
            sink.error(sl.rgb(im_id), "rgb image is missing")
            complete.discard(im_id)
        expected["rgb"].update(names)
        dn = layout.image_name(im_id, "png")
        expected["depth"].add(dn)
        if listing["depth"] is not None and dn not in listing["depth"]:
            sink.error(sl.depth(im_id), "depth image is missing")
            complete.discard(im_id)
        for gt_id in range(len(sgt[im_id])):
            mn = layout.mask_name(im_id, gt_id)
            for sub in ("mask", "mask_visib"):
                expected[sub].add(mn)
                if listing[sub] is None or mn not in listing[sub]:
                    sink.error(sl.dir / sub / mn, f"{sub} of gt {gt_id} is missing")
                    complete.discard(im_id)
    pattern = {"rgb": layout.IMAGE_RE, "depth": layout.IMAGE_RE, "mask": layout.MASK_RE, "mask_visib": layout.MASK_RE}
    for sub, names in listing.items():
        for n in sorted((names or set()) - expected[sub]):
            if pattern[sub].match(n):
                sink.error(sl.dir / sub / n, "stray file: not referenced by scene_gt.json")
    return complete


def check_scene(sl: layout.SceneLayout, ctx: Context) -> SceneResult:
    sink = _Sink(ctx.root)
    try:
        cams = jsonio.load_scene_camera(sl.scene_camera)
        sgt = jsonio.load_scene_gt(sl.scene_gt, check_rotation=False)
        info = jsonio.load_scene_gt_info(sl.scene_gt_info)
    except FormatError as exc:
        sink.format_error(exc)
        return SceneResult(sink.items, 0, 0, 0, {}, False)
    im_ids = _check_json_ids(sl, cams, sgt, info, sink)
    _check_geometry(sl, im_ids, cams, sgt, info, ctx, sink)
    complete = _check_files(sl, im_ids, sgt, sink)
    coco = _load_coco(sl, sink)
    check_ids = sorted(complete)
    if ctx.sample is not None and len(check_ids) > ctx.sample:
        check_ids = sorted(random.Random(sl.scene_id).sample(check_ids, ctx.sample))
    n_inst = 0
    coco_anns = _coco_by_image(coco, sl, sink) if coco is not None else None
    for im_id in check_ids:
        n_inst += _check_image(sl, im_id, cams[im_id], sgt[im_id], info[im_id], ctx, sink,
                               None if coco_anns is None else coco_anns.get(im_id, []))
    if coco is not None:
        _check_coco_images(sl, coco, im_ids, sink)
    _check_valid_poses(sl, sgt, info, im_ids, ctx, sink)
    visib = {i: [(g["obj_id"], gi["visib_fract"]) for g, gi in zip(sgt[i], info[i])] for i in im_ids}
    return SceneResult(sink.items, len(sgt), len(check_ids), n_inst, visib, True)


def _check_image(sl, im_id, cam, gts, infos, ctx: Context, sink, anns) -> int:
    size = (ctx.camera["width"], ctx.camera["height"]) if ctx.camera else None
    rgb_path = sl.find_rgb(im_id)
    try:
        w, h = images.header_size(rgb_path)
        if size is not None and (w, h) != size:
            sink.error(rgb_path, f"size {w}x{h} differs from camera.json {size[0]}x{size[1]}")
        size = size or (w, h)
    except FormatError as exc:
        sink.format_error(exc)
        return 0
    dpath = sl.depth(im_id)
    try:
        depth_raw = images.load_depth_raw(dpath)
    except FormatError as exc:
        sink.format_error(exc)
        return 0
    if (depth_raw.shape[1], depth_raw.shape[0]) != size:
        sink.error(dpath, f"size {depth_raw.shape[1]}x{depth_raw.shape[0]} differs from {size[0]}x{size[1]}")
        return 0
    depth_mm = depth_raw.astype(np.float32) * np.float32(cam["depth_scale"])
    K = cam["cam_K"]
    W, H = size
    expected_coco = []
    for gt_id, (g, gi) in enumerate(zip(gts, infos)):
        mpath, vpath = sl.mask(im_id, gt_id), sl.mask_visib(im_id, gt_id)
        m8, v8 = _load_mask_u8(mpath, sink, size), _load_mask_u8(vpath, sink, size)
        if m8 is None or v8 is None:
            continue
        rm, rv = cv2.boundingRect(m8), cv2.boundingRect(v8)
        _check_values(m8, rm, mpath, sink)
        _check_values(v8, rv, vpath, sink)
        M, V = m8 > 0, v8 > 0
        _check_gt_info(sl, im_id, gt_id, M, V, rm, rv, depth_raw, gi, W, H, sink)
        if gi["visib_fract"] > 0 and g["obj_id"] in ctx.models:
            md = ctx.models[g["obj_id"]]
            _check_projection(sl, im_id, gt_id, K, g, md, M, mpath, sink)
            _check_depth(sl, im_id, gt_id, K, g, md, V, depth_mm, dpath, ctx.depth_tol, sink)
        if rv[2] > 0:
            expected_coco.append((gt_id, g["obj_id"], V, rm, int(np.count_nonzero(V)), gi["visib_fract"]))
    if anns is not None:
        _check_coco_image(sl, im_id, anns, expected_coco, sink)
    return len(gts)


def _check_gt_info(sl, im_id, gt_id, M, V, rm, rv, depth_raw, gi, W, H, sink) -> None:
    w = f"image {im_id} gt {gt_id}"
    vpath = sl.mask_visib(im_id, gt_id)
    x, y, ww, hh = rv
    if ww and np.any(V[y : y + hh, x : x + ww] & ~M[y : y + hh, x : x + ww]):
        sink.error(vpath, "mask_visib is not inside mask")
    n_m, n_v = int(np.count_nonzero(M)), int(np.count_nonzero(V))
    x, y, ww, hh = rm
    n_valid = int(np.count_nonzero(M[y : y + hh, x : x + ww] & (depth_raw[y : y + hh, x : x + ww] > 0))) if ww else 0
    f = sl.scene_gt_info
    if gi["px_count_visib"] != n_v:
        sink.error(f, f"{w}: px_count_visib is {gi['px_count_visib']} but mask_visib has {n_v} pixels")
    if gi["px_count_valid"] != n_valid:
        sink.error(f, f"{w}: px_count_valid is {gi['px_count_valid']} but mask ∩ valid depth has {n_valid} pixels")
    truncated = ww == 0 or x == 0 or y == 0 or x + ww == W or y + hh == H
    if (gi["px_count_all"] != n_m) if not truncated else (gi["px_count_all"] < n_m):
        rel = "at least" if truncated else "exactly"
        sink.error(f, f"{w}: px_count_all is {gi['px_count_all']} but mask has {rel} {n_m} pixels")
    pa = gi["px_count_all"]
    vf = gi["px_count_visib"] / pa if pa > 0 else 0.0
    if abs(gi["visib_fract"] - vf) > VISIB_TOL:
        sink.error(f, f"{w}: visib_fract is {gi['visib_fract']:.6f} but px_count_visib / px_count_all = {vf:.6f}")
    bv = _bbox_from_rect(rv)
    if gi["bbox_visib"] != bv:
        sink.error(f, f"{w}: bbox_visib is {gi['bbox_visib']} but mask_visib gives {bv}")
    bo = gi["bbox_obj"]
    if n_v == 0:
        if bo != NO_BBOX:
            sink.error(f, f"{w}: bbox_obj is {bo} but nothing is visible (expected {NO_BBOX})")
    elif bo == NO_BBOX or bo[2] < 0 or bo[3] < 0:
        sink.error(f, f"{w}: bbox_obj is {bo} but the instance is visible")
    elif ww:
        # not truncated: bbox_obj is exactly the mask's box; truncated: the mask's box lies inside it
        clipped = [max(bo[0], 0), max(bo[1], 0), min(bo[0] + bo[2], W - 1), min(bo[1] + bo[3], H - 1)]
        inimg = [x, y, x + ww - 1, y + hh - 1]
        inside = clipped[0] <= inimg[0] and clipped[1] <= inimg[1] and inimg[2] <= clipped[2] and inimg[3] <= clipped[3]
        if (clipped != inimg) if not truncated else not inside:
            sink.error(f, f"{w}: bbox_obj {bo} (as [x0,y0,x1,y1] in the image: {clipped}) disagrees with the "
                          f"mask's {inimg}")


def _check_projection(sl, im_id, gt_id, K, g, md: ModelData, M, mpath, sink) -> None:
    p = md.points @ g["cam_R_m2c"].T + g["cam_t_m2c"]
    front = p[:, 2] > 1e-3
    if not front.any():
        return
    uv = (p[front] @ K.T)[:, :2] / p[front, 2:3]
    u, v = np.rint(uv[:, 0]).astype(int), np.rint(uv[:, 1]).astype(int)
    H, W = M.shape
    # one pixel clear of the border: there the true silhouette continues outside the image
    inside = (u >= 1) & (u < W - 1) & (v >= 1) & (v < H - 1)
    if np.count_nonzero(M) < PROJ_MIN_PIXELS:
        return  # too small to judge at pixel precision
    if inside.sum() < 3 and np.count_nonzero(M[1:-1, 1:-1]) >= PROJ_MIN_PIXELS:
        sink.error(mpath, "projected model points fall outside the image although the instance is visible "
                          "(pose, units or axes wrong?)")
        return
    share = float(_inside_dilated(M, u[inside], v[inside]).mean())
    if share < PROJ_MIN_INSIDE:
        sink.error(mpath, f"only {100 * share:.0f}% of the projected model points fall inside the mask "
                          "(pose, units or axes wrong?)")


def _check_depth(sl, im_id, gt_id, K, g, md: ModelData, V, depth_mm, dpath, tol, sink) -> None:
    R, t = g["cam_R_m2c"], g["cam_t_m2c"]
    p = md.depth_points @ R.T + t
    n = md.depth_normals @ R.T
    sel = (np.einsum("ij,ij->i", n, p) < 0) & (p[:, 2] > 1e-3)
    if sel.sum() < 10:
        return
    p = p[sel]
    uv = (p @ K.T)[:, :2] / p[:, 2:3]
    H, W = V.shape
    ok = (uv[:, 0] >= 0) & (uv[:, 0] < W - 1) & (uv[:, 1] >= 0) & (uv[:, 1] < H - 1)
    uv, z = uv[ok], p[ok, 2]
    u0, v0 = np.floor(uv[:, 0]).astype(int), np.floor(uv[:, 1]).astype(int)
    a, b = uv[:, 0] - u0, uv[:, 1] - v0
    # bilinear depth at the point's sub-pixel position, where all four neighbours see this instance
    corners = [(v0, u0, (1 - a) * (1 - b)), (v0, u0 + 1, a * (1 - b)), (v0 + 1, u0, (1 - a) * b), (v0 + 1, u0 + 1, a * b)]
    keep = np.ones(len(z), bool)
    d = np.zeros(len(z))
    for vv, uu, wgt in corners:
        dv = depth_mm[vv, uu]
        keep &= V[vv, uu] & (dv > 0)
        d += wgt * dv
    if keep.sum() < 10:
        return
    err = float(np.median(np.abs(d[keep] - z[keep])))
    if err > tol:
        sink.error(dpath, f"gt {gt_id}: depth at visible pixels differs from the model at the GT pose by "
                          f"{err:.1f} mm (median; tolerance {tol:g} mm; depth_scale or pose wrong?)")


# ---------------------------------------------------------------- COCO


def _load_coco(sl, sink) -> dict | None:
    if not sl.scene_gt_coco.exists():
        sink.warning(sl.scene_gt_coco, "scene_gt_coco.json is missing (optional; make it with calc_gt_coco)")
        return None
    try:
        coco = jsonio.load_json(sl.scene_gt_coco)
        for k in ("images", "annotations", "categories"):
            if not isinstance(coco.get(k) if isinstance(coco, dict) else None, list):
                raise FormatError(f"missing list '{k}'", sl.scene_gt_coco)
        return coco
    except FormatError as exc:
        sink.format_error(exc)
        return None


def _coco_by_image(coco, sl, sink) -> dict[int, list]:
    out: dict[int, list] = {}
    for a in coco["annotations"]:
        if not isinstance(a, dict) or "image_id" not in a or "segmentation" not in a:
            sink.error(sl.scene_gt_coco, f"annotation {a.get('id') if isinstance(a, dict) else a!r}: malformed")
            continue
        out.setdefault(a["image_id"], []).append(a)
    return out


def _check_coco_image(sl, im_id, anns, expected, sink) -> None:
    f = sl.scene_gt_coco
    if len(anns) != len(expected):
        sink.error(f, f"image {im_id}: {len(anns)} annotations but {len(expected)} instances have a non-empty mask_visib")
        return
    for a, (gt_id, obj_id, V, rm, area, vf) in zip(anns, expected):
        w = f"image {im_id} annotation {a.get('id')} (gt {gt_id})"
        if a.get("category_id") != obj_id:
            sink.error(f, f"{w}: category_id {a.get('category_id')} but scene_gt.json has obj_id {obj_id}")
        try:
            seg = a["segmentation"]
            # canonical uncompressed RLE (the toolkit's) compares as a list; anything else via pycocotools
            same = (isinstance(seg, dict) and seg.get("counts") == coco_mod.binary_mask_to_rle(V)["counts"]
                    and list(seg.get("size", [])) == list(V.shape)) or _rle_key(seg) == _encode_key(V)
        except Exception:
            sink.error(f, f"{w}: segmentation is not a valid RLE of size {list(V.shape)}")
            continue
        if not same:
            sink.error(f, f"{w}: segmentation does not decode to mask_visib")
        if a.get("area") != area:
            sink.error(f, f"{w}: area {a.get('area')} but mask_visib has {area} pixels")
        if a.get("bbox") != [int(v) for v in rm]:
            sink.error(f, f"{w}: bbox {a.get('bbox')} but the mask gives {list(map(int, rm))} (COCO w = xmax - xmin + 1)")
        if bool(a.get("ignore")) != (vf < coco_mod.IGNORE_VISIB_FRACT):
            sink.error(f, f"{w}: ignore is {a.get('ignore')} but visib_fract is {vf:.3f}")


def _check_coco_images(sl, coco, im_ids, sink) -> None:
    listed = {im.get("id"): im for im in coco["images"] if isinstance(im, dict)}
    for im_id in im_ids:
        im = listed.get(im_id)
        if im is None:
            sink.error(sl.scene_gt_coco, f"image {im_id} is not listed in 'images'")
            continue
        if not (sl.dir / str(im.get("file_name", ""))).exists():
            sink.error(sl.scene_gt_coco, f"image {im_id}: file_name {im.get('file_name')!r} does not exist")
    for k in sorted(set(listed) - set(im_ids), key=str):
        sink.error(sl.scene_gt_coco, f"image {k} is listed but not in scene_gt.json")
    anns_ids = {a.get("image_id") for a in coco["annotations"] if isinstance(a, dict)}
    for k in sorted(anns_ids - set(im_ids), key=str):
        sink.error(sl.scene_gt_coco, f"annotations refer to image {k}, which is not in scene_gt.json")


# ---------------------------------------------------------------- valid poses, summary, targets


def _check_valid_poses(sl, sgt, info, im_ids, ctx: Context, sink) -> None:
    if not sl.valid_poses.exists():
        return  # hwangmod's extension: optional for other datasets
    try:
        obj_ids, flags = valid_poses.read_valid_poses(sl.valid_poses)
    except FormatError as exc:
        sink.format_error(exc)
        return
    if sorted(obj_ids) != sorted(ctx.obj_ids):
        sink.error(sl.valid_poses, f"header classes {obj_ids} differ from models_info.json {sorted(ctx.obj_ids)}")
        return
    want = valid_poses.scene_flags({i: sgt[i] for i in im_ids}, info, obj_ids, ctx.min_visib_fract)
    for im_id in sorted(set(want) | set(flags)):
        if flags.get(im_id) != want.get(im_id):
            sink.error(sl.valid_poses, f"image {im_id}: flags {flags.get(im_id)} but gt_info gives {want.get(im_id)}")


def _check_split_level(root: Path, split: str, visib: dict, ctx: Context, sink) -> None:
    dl = layout.DatasetLayout(root)
    sdir = dl.split_dir(split)
    for d in sorted(sdir.iterdir()):
        if d.name.startswith(".tmp-"):
            sink.warning(d, "temporary folder of an interrupted render (rerun the job to finish it)")
        elif d.is_dir() and not layout.SCENE_DIR_RE.match(d.name):
            sink.warning(d, "folder is not a 6-digit scene id")
    sp = sdir / layout.VALID_POSES_SUMMARY
    if sp.exists():
        try:
            got = jsonio.load_json(sp)
        except FormatError as exc:
            sink.format_error(exc)
            return
        scenes = {sid: ({i: [{"obj_id": o} for o, _ in v] for i, v in ims.items()},
                        {i: [{"visib_fract": f} for _, f in v] for i, v in ims.items()}) for sid, ims in visib.items()}
        want = json.loads(jsonio.dumps(valid_poses.split_summary(scenes, ctx.obj_ids, ctx.min_visib_fract)))
        for k in sorted(set(want) | set(got)):
            if want.get(k) != got.get(k):
                if isinstance(want.get(k), dict) and isinstance(got.get(k), dict):
                    diff = [f for f in want[k] if want[k].get(f) != got[k].get(f)]
                    sink.error(sp, f"class {k}: {', '.join(diff)} disagree with the scenes' gt_info")
                else:
                    sink.error(sp, f"entry {k!r} disagrees with the scenes' gt_info")


def _check_targets(root: Path, split: str, visib: dict, sink) -> None:
    path = layout.DatasetLayout(root).targets("bop19")
    if not path.exists():
        sink.warning(path, f"test targets are missing for test split {split}")
        return
    try:
        tg = jsonio.load_targets(path)
    except FormatError as exc:
        sink.format_error(exc)
        return
    scenes = {sid: ({i: [{"obj_id": o} for o, _ in v] for i, v in ims.items()},
                    {i: [{"visib_fract": f} for _, f in v] for i, v in ims.items()}) for sid, ims in visib.items()}
    want = {(t["scene_id"], t["im_id"], t["obj_id"]): t["inst_count"] for t in targets.targets_bop19(scenes)}
    got = {(t["scene_id"], t["im_id"], t["obj_id"]): t["inst_count"] for t in tg}
    listed_images = {k[:2] for k in got}
    for k, n in sorted(got.items()):
        if want.get(k) != n:
            sink.error(path, f"scene {k[0]} image {k[1]} obj {k[2]}: inst_count {n} but gt_info gives "
                             f"{want.get(k, 0)} instances with visib_fract >= {targets.TARGET_MIN_VISIB}")
    for k in sorted(set(want) - set(got)):
        if k[:2] in listed_images:
            sink.error(path, f"scene {k[0]} image {k[1]}: obj {k[2]} is missing ({want[k]} eligible instances)")


# ---------------------------------------------------------------- driver

_CTX: Context | None = None


def _init_worker(ctx):
    global _CTX
    _CTX = ctx


def _scene_task(args):
    split, sid = args
    return split, sid, check_scene(layout.DatasetLayout(_CTX.root).scene(split, sid), _CTX)


def validate_dataset(root, splits=None, workers: int = 1, sample: int | None = None, depth_tol: float = 2.0,
                     progress: bool = False) -> Report:
    """Check a BOP dataset; raises HwangmodError only when it cannot run (no such folder, no split)."""
    root = Path(root)
    t0 = time.perf_counter()
    if not root.is_dir():
        raise HwangmodError("dataset folder not found", root)
    dl = layout.DatasetLayout(root)
    all_splits = dl.splits()
    if splits:
        for s in splits:
            if s not in all_splits:
                raise HwangmodError(f"split {s!r} not found (have: {', '.join(all_splits) or 'none'})", root)
    else:
        splits = all_splits
        if not splits:
            raise HwangmodError("no split with 6-digit scene folders found: not a BOP dataset?", root)
    if sample is not None and sample < 1:
        raise HwangmodError("--sample must be at least 1")
    sink = _Sink(root)
    camera = None
    try:
        camera = jsonio.load_camera(dl.camera)
    except FormatError as exc:
        sink.format_error(exc)
    infos, models = check_models(root, sink)
    report = Report(str(root), list(splits))
    for split in splits:
        min_vf = 0.0
        sp = dl.split_dir(split) / layout.VALID_POSES_SUMMARY
        try:
            min_vf = float(jsonio.load_json(sp).get("min_visib_fract", 0.0)) if sp.exists() else 0.0
        except (FormatError, AttributeError, TypeError, ValueError):
            pass
        ctx = Context(root, camera, sorted(infos), models, sample, depth_tol, min_vf)
        tasks = [(split, sid) for sid in dl.scene_ids(split)]
        visib = {}
        for _, sid, res in _map(tasks, ctx, workers, progress):
            sink.items.extend(res.findings)
            report.scenes += 1
            report.images += res.images
            report.images_checked += res.images_checked
            report.instances_checked += res.instances_checked
            if res.ok:
                visib[sid] = res.visib
        _check_split_level(root, split, visib, ctx, sink)
        if split.startswith("test"):
            _check_targets(root, split, visib, sink)
    report.findings = sorted(set(sink.items))
    report.seconds = time.perf_counter() - t0
    return report


def _map(tasks, ctx, workers, progress):
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(tasks), unit="scene", desc="validate", file=sys.stderr, dynamic_ncols=True)
    if workers <= 1 or len(tasks) <= 1:
        _init_worker(ctx)
        for t in tasks:
            yield _scene_task(t)
            bar and bar.update(1)
    else:
        import multiprocessing as mp

        with mp.get_context("fork").Pool(workers, initializer=_init_worker, initargs=(ctx,)) as pool:
            for r in pool.imap(_scene_task, tasks, chunksize=max(1, min(16, len(tasks) // (4 * workers)))):
                yield r
                bar and bar.update(1)
    bar and bar.close()


def run_cli(args) -> int:
    report = validate_dataset(args.dataset, args.split, workers=args.workers, sample=args.sample,
                              depth_tol=args.depth_tol, progress=not args.json and sys.stderr.isatty())
    if args.json:
        print(json.dumps(report.to_json(), indent=1))
    else:
        for f in report.findings:
            print(f.line())
        print(report.summary_line())
    return 1 if report.errors else 0
