"""Scene JSON and geometry checks: ids agree across scene_camera / scene_gt / scene_gt_info; cam_K is a
pinhole matrix; poses are rotations (near-rotations in other tools' datasets), in mm and in front of the
camera when visible; the world is static across a scene's views (cam_*_w2c consistent with cam_*_m2c
within STATIC_MM / STATIC_DEG; in other tools' datasets within each physical scene of a chunk); hwangmod's
optional ``ripeness`` key is a number in 0..1 and separates the classes (every ripe fruit riper than every
unripe one in a scene)."""

from __future__ import annotations

import numpy as np

from hwangmod.bop import layout, rotations
from hwangmod.core.classes import as_class_map
from hwangmod.core.geometry import rotation_angle_deg
from hwangmod.validate.context import SceneContext
from hwangmod.validate.report import short

STATIC_MM, STATIC_DEG = 1.0, 0.5  # tolerance of the static-world check across a scene's views
MIN_DISTANCE_MM = 10.0  # a visible object closer than this suggests metres written as mm
CAM_K_DIFFERS = f"cam_K differs from {layout.CAMERA_JSON}"  # per-image warning (runner merges it per split)


def check_json_ids(sc: SceneContext) -> list[int]:
    """Ids missing from or extra in scene_camera / scene_gt_info; returns the images all three agree on
    (same id, as many gt_info entries as gt entries)."""
    sl, sink, cams, sgt = sc.sl, sc.sink, sc.cams, sc.gt
    info = sc.info if sc.info is not None else {i: sgt[i] for i in sgt}  # no gt_info: nothing to compare
    gt_name = sl.scene_gt.name
    ids_g = set(sgt)
    for path, ids in ((sl.scene_camera, set(cams)), (sl.scene_gt_info, set(info))):
        missing, extra = sorted(ids_g - ids), sorted(ids - ids_g)
        if missing:
            sink.error(path, f"image ids {short(missing)} of {gt_name} are missing")
        if extra:
            sink.error(path, f"image ids {short(extra)} are not in {gt_name}")
    common = sorted(ids_g & set(cams) & set(info))
    for im_id in common:
        if len(sgt[im_id]) != len(info[im_id]):
            sink.error(sl.scene_gt_info, f"image {im_id}: {len(info[im_id])} entries but {gt_name} has {len(sgt[im_id])}")
    return [i for i in common if len(sgt[i]) == len(info[i])]


def _is_rotation(R) -> tuple[bool, float]:
    det = float(np.linalg.det(R))
    return abs(det - 1) <= rotations.STRICT_TOL and np.allclose(R @ R.T, np.eye(3), atol=rotations.STRICT_TOL), det


def _check_rotation(sc: SceneContext, R, where: str) -> None:
    """hwangmod's datasets: a rotation to 1e-4. Other tools' rounded files: a near-rotation
    (:mod:`hwangmod.bop.rotations`) is tallied (one warning per split), anything else is an error."""
    ok, det = _is_rotation(R)
    if ok:
        return
    if not sc.run.exact and rotations.is_near_rotation(R):
        dev = rotations.deviation(R)
        sc.sink.tally("near_rotation", 1, dev, f"{sc.sink.rel(sc.sl.scene_gt)} {where}")
        return
    sc.sink.error(sc.sl.scene_gt, f"{where}: cam_R_m2c is not a rotation (det {det:+.4f}, R Rᵀ ≠ I)")


def _check_camera(sc: SceneContext, im_id: int) -> None:
    c, cam, sink, f = sc.cams[im_id], sc.run.camera, sc.sink, sc.sl.scene_camera
    K = c["cam_K"]
    where = f"image {im_id}"
    if not (K[0, 0] > 0 and K[1, 1] > 0 and K[0, 1] == 0 and K[1, 0] == 0 and np.allclose(K[2], [0, 0, 1])):
        sink.error(f, f"{where}: cam_K is not a pinhole matrix [[fx,0,cx],[0,fy,cy],[0,0,1]]")
    elif cam is not None:
        W, H = cam["width"], cam["height"]
        if not (0 <= K[0, 2] <= W and 0 <= K[1, 2] <= H):
            sink.error(f, f"{where}: principal point ({K[0, 2]:.1f}, {K[1, 2]:.1f}) outside the {W}x{H} image")
        if not np.allclose(K, cam["K"], rtol=1e-6, atol=1e-6):
            sink.warning(f, f"{where}: {CAM_K_DIFFERS}")
    if c["depth_scale"] <= 0:
        sink.error(f, f"{where}: depth_scale must be positive, got {c['depth_scale']}")


def _check_poses(sc: SceneContext, im_id: int) -> None:
    sink, f = sc.sink, sc.sl.scene_gt
    for gt_id, g in enumerate(sc.gt[im_id]):
        w = f"image {im_id} gt {gt_id}"
        R, t = g["cam_R_m2c"], g["cam_t_m2c"]
        _check_rotation(sc, R, w)
        if g["obj_id"] not in sc.run.obj_ids:
            sink.error(f, f"{w}: obj_id {g['obj_id']} is not in {layout.MODELS_INFO}")
        r = g.get("ripeness", 0.0)  # hwangmod's extra key (the toolkit ignores it)
        if isinstance(r, bool) or not isinstance(r, (int, float)) or not 0.0 <= r <= 1.0:
            sink.error(f, f"{w}: ripeness {r!r} is not a number in 0..1")
        if sc.info is None or sc.info[im_id][gt_id]["visib_fract"] <= 0:
            continue  # a hidden object may be anywhere, even behind the camera (all objects are listed)
        if t[2] <= 0:
            sink.error(f, f"{w}: cam_t_m2c z = {t[2]:.3f} mm, behind the camera although visible")
        elif np.linalg.norm(t) < MIN_DISTANCE_MM:
            sink.error(f, f"{w}: cam_t_m2c = {np.round(t, 4).tolist()} is {np.linalg.norm(t):.3f} mm from "
                       "the camera (metres instead of mm?)")


def _check_static_world(sc: SceneContext) -> None:
    """The model->world pose of each gt_id is the same in every view that has cam_R_w2c/cam_t_w2c."""
    sink, f, im_ids = sc.sink, sc.sl.scene_camera, sc.im_ids
    with_w2c = [i for i in im_ids if "cam_R_w2c" in sc.cams[i]]
    if with_w2c and len(with_w2c) != len(im_ids):
        sink.error(f, f"cam_R_w2c/cam_t_w2c given for {len(with_w2c)} of {len(im_ids)} images")
    if not sc.run.exact:
        _check_chunk_world(sc, with_w2c)
        return
    ref = None
    for im_id in with_w2c:
        poses = _world_poses(sc, im_id)
        if poses is None:
            return
        if ref is None:
            ref = (im_id, poses)
            continue
        if [p[0] for p in poses] != [p[0] for p in ref[1]]:
            continue  # different object lists: not comparable
        for gt_id, dt, da in _movers(poses, ref[1])[:1]:
            sink.error(f, f"image {im_id}: gt {gt_id} moves {dt:.1f} mm / {da:.1f}° in the world "
                       f"relative to image {ref[0]} (cam_R_w2c/cam_t_w2c inconsistent with cam_R_m2c/cam_t_m2c)")


def _world_poses(sc: SceneContext, im_id: int) -> list | None:
    """[(obj_id, R_m2w, t_m2w)] of an image's instances; None after reporting a cam_R_w2c that is no rotation."""
    c = sc.cams[im_id]
    Rw, tw = c["cam_R_w2c"], c["cam_t_w2c"]
    ok, det = _is_rotation(Rw)
    if not ok and (sc.run.exact or not rotations.is_near_rotation(Rw)):
        sc.sink.error(sc.sl.scene_camera, f"image {im_id}: cam_R_w2c is not a rotation (det {det:+.4f})")
        return None
    return [(g["obj_id"], Rw.T @ g["cam_R_m2c"], Rw.T @ (g["cam_t_m2c"] - tw)) for g in sc.gt[im_id]]


def _movers(poses, ref) -> list[tuple[int, float, float]]:
    """[(gt_id, mm, degrees)] of the objects whose world pose differs from ``ref``'s beyond the tolerance."""
    out = []
    for gt_id, ((_, R1, t1), (_, R0, t0)) in enumerate(zip(poses, ref)):
        dt, da = float(np.linalg.norm(t1 - t0)), rotation_angle_deg(R1 @ R0.T)
        if dt > STATIC_MM or da > STATIC_DEG:
            out.append((gt_id, dt, da))
    return out


def _check_chunk_world(sc: SceneContext, with_w2c: list[int]) -> None:
    """Another tool's scene folder is a chunk that may hold several physical scenes (BlenderProc writes up
    to 1,000 frames of many scenes into one). Views are grouped into physical scenes: a view joins the
    first group whose reference view has the same object list and in which at least half of the objects
    (and two or more) keep their world pose; within a group an object that moves is an error. The number
    of physical scenes found is tallied (``chunk_scenes``: one note per split)."""
    groups: list[tuple[int, list]] = []
    for im_id in with_w2c:
        poses = _world_poses(sc, im_id)
        if poses is None:
            return
        for ref_im, ref in groups:
            if [p[0] for p in poses] != [p[0] for p in ref]:
                continue
            moved = _movers(poses, ref)
            if len(poses) - len(moved) >= max(2, (len(poses) + 1) // 2):
                for gt_id, dt, da in moved[:1]:
                    sc.sink.error(sc.sl.scene_camera, f"image {im_id}: gt {gt_id} moves {dt:.1f} mm / {da:.1f}° in "
                                  f"the world relative to image {ref_im}, while {len(poses) - len(moved)} of its "
                                  f"{len(poses)} objects stay (cam_R_w2c/cam_t_w2c inconsistent with cam_R_m2c/cam_t_m2c)")
                break
        else:
            groups.append((im_id, poses))
    if len(groups) > 1:
        sc.sink.tally("chunk_scenes", 1, len(groups), sc.sink.rel(sc.sl.dir))


def camera_matrices(sc: SceneContext) -> dict[tuple, int]:
    """{cam_K as a 9-tuple of floats (px): number of images of the scene using it}, over ``sc.im_ids``."""
    out: dict[tuple, int] = {}
    for im_id in sc.im_ids:
        k = tuple(float(x) for x in np.asarray(sc.cams[im_id]["cam_K"]).ravel())
        out[k] = out.get(k, 0) + 1
    return out


def _fmt_k(K) -> str:
    K = np.asarray(K, float).reshape(3, 3)
    return f"fx {K[0, 0]:g}, fy {K[1, 1]:g}, cx {K[0, 2]:g}, cy {K[1, 2]:g}"


def camera_json_disagrees(camera: dict | None, cams: dict[tuple, int]) -> str | None:
    """The split-level camera check: when every image of a split has one cam_K and camera.json's K is not
    it (same tolerance as the per-image warning), a message stating both; else None."""
    if camera is None or len(cams) != 1:
        return None
    (k, n), = cams.items()
    if np.allclose(np.reshape(k, (3, 3)), camera["K"], rtol=1e-6, atol=1e-6):
        return None
    return (f"{layout.CAMERA_JSON} has {_fmt_k(camera['K'])} but all {n} images of the split use one cam_K with "
            f"{_fmt_k(k)} ({layout.CAMERA_JSON} stale or from another camera?)")


def check_geometry(sc: SceneContext) -> None:
    """Camera and pose geometry of every image in ``sc.im_ids``, then the static-world check."""
    for im_id in sc.im_ids:
        _check_camera(sc, im_id)
        _check_poses(sc, im_id)
    _check_static_world(sc)
    _check_ripeness_classes(sc)


def _check_ripeness_classes(sc: SceneContext) -> None:
    """The class is derived from ripeness by one threshold (r >= t: ripe), so within a scene every ripe
    fruit's ripeness must exceed every unripe fruit's (checked without knowing t)."""
    by: dict[str, list[float]] = {"ripe": [], "unripe": []}
    cm = as_class_map(sc.run.obj_ids)
    for im_id in sc.im_ids:
        for g in sc.gt[im_id]:
            r, c = g.get("ripeness"), cm.get(g["obj_id"])
            if c in by and isinstance(r, (int, float)) and not isinstance(r, bool):
                by[c].append(float(r))
    if by["ripe"] and by["unripe"] and max(by["unripe"]) >= min(by["ripe"]):
        sc.sink.error(sc.sl.scene_gt, f"ripeness does not agree with the classes: an unripe fruit has "
                      f"{max(by['unripe']):.3f} >= a ripe fruit's {min(by['ripe']):.3f}")
