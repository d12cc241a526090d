"""Pose errors as the BOP toolkit's ``pose_error.py`` defines them, plus vectorised batch versions.

Poses: R (3x3), t (3,) in mm, model -> camera (OpenCV frame); ``pts`` model points (N,3) in mm, normally
the models_eval vertices; K 3x3 in pixels. Points are posed with :func:`hwangmod.core.geometry.transform` and
projected with :func:`hwangmod.core.geometry.project_cam` (the rasteriser's arithmetic); the batched MSPD
keeps its own homogeneous form, vectorised over the symmetries. ``syms``: the (R, t) list of :func:`symmetry_transforms`.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from hwangmod.core.boxes import projected_box_cam
from hwangmod.core.geometry import project_cam, transform

MAX_SYM_DISC_STEP = 0.01  # the toolkit's default: continuous symmetries in ceil(pi / 0.01) = 315 steps


def add(R_e, t_e, R_g, t_g, pts) -> float:
    """Average distance of corresponding model points (mm)."""
    return float(np.linalg.norm(transform(R_e, t_e, pts) - transform(R_g, t_g, pts), axis=1).mean())


def adi(R_e, t_e, R_g, t_g, pts, tree: cKDTree | None = None) -> float:
    """ADD-S: mean distance from each GT-posed point to the nearest estimated-posed point (mm).

    Computed in the model frame of the estimate (distances are rigid-invariant), so one KD-tree of the
    model (``tree``, built once per model) serves every pose.
    """
    pts = np.asarray(pts, float)
    tree = tree or cKDTree(pts)
    q = (transform(R_g, t_g, pts) - np.asarray(t_e, float).reshape(1, 3)) @ np.asarray(R_e, float)
    return float(tree.query(q, k=1)[0].mean())


def re(R_e, R_g) -> float:
    """Rotation error: angle of R_e R_g^-1 in degrees."""
    c = (np.trace(np.asarray(R_e) @ np.asarray(R_g).T) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def te(t_e, t_g) -> float:
    """Translation error ‖t_g − t_e‖ (mm)."""
    return float(np.linalg.norm(np.asarray(t_g, float).ravel() - np.asarray(t_e, float).ravel()))


def proj(R_e, t_e, R_g, t_g, K, pts) -> float:
    """Mean 2D distance of the projected model points (px)."""
    uv_e, uv_g = project_cam(K, transform(R_e, t_e, pts))[0], project_cam(K, transform(R_g, t_g, pts))[0]
    return float(np.linalg.norm(uv_e - uv_g, axis=1).mean())


def _axis_rotation(angle, axis):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    Kx = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * Kx + (1 - np.cos(angle)) * Kx @ Kx


def symmetry_transforms(model_info: dict, max_sym_disc_step: float = MAX_SYM_DISC_STEP):
    """The toolkit's ``get_symmetry_transformations``: identity and discrete symmetries, each combined with
    the continuous ones discretised into ceil(pi / step) rotations (i = 0 .. n−1, identity included).

    Returns (R (S,3,3), t (S,3)) with x -> R x + t in the model frame (mm).
    """
    disc = [(np.eye(3), np.zeros(3))]
    for s in model_info.get("symmetries_discrete", []) or []:
        M = np.asarray(s, float).reshape(4, 4)
        disc.append((M[:3, :3], M[:3, 3]))
    cont = []
    for s in model_info.get("symmetries_continuous", []) or []:
        axis, offset = np.asarray(s["axis"], float), np.asarray(s["offset"], float)
        n = int(np.ceil(np.pi / max_sym_disc_step))
        for i in range(n):
            R = _axis_rotation(i * 2.0 * np.pi / n, axis)
            cont.append((R, -R @ offset + offset))
    out = []
    for Rd, td in disc:
        if cont:
            out += [(Rc @ Rd, Rc @ td + tc) for Rc, tc in cont]
        else:
            out.append((Rd, td))
    return np.stack([r for r, _ in out]), np.stack([t for _, t in out])


def sym_points(pts, syms) -> np.ndarray:
    """The model points under every symmetry, (S, P, 3) in the model frame; compute once per model."""
    Rs, ts = syms
    return np.einsum("sij,pj->spi", Rs, np.asarray(pts, float)) + ts[:, None, :]


BOUND_POINTS = 64  # points of the exact lower-bound pass in _min_over_syms


def _min_over_syms(dist, n_sym: int, n_pts: int) -> float:
    """min over S of max over p of dist(S, p), exactly, without evaluating every S on every point.

    A first pass on a fixed subset of points gives a lower bound of each S's max; symmetries are then
    evaluated in full in order of their bound until the bound exceeds the best full value (a skipped S's
    true max is >= its bound >= the best). ``dist(s_idx, p_idx)`` -> (len(s_idx), len(p_idx)).
    """
    sub = np.unique(np.linspace(0, n_pts - 1, min(n_pts, BOUND_POINTS)).astype(int))
    lb = dist(np.arange(n_sym), sub).max(axis=1)
    order = np.argsort(lb, kind="stable")
    best, allp = np.inf, np.arange(n_pts)
    for i in range(0, n_sym, 8):
        cand = order[i:i + 8]
        cand = cand[lb[cand] < best]
        if cand.size == 0:
            break
        best = min(best, float(dist(cand, allp).max(axis=1).min()))
    return best


def mssd(R_e, t_e, R_g, t_g, pts, syms, sp=None) -> float:
    """Maximum symmetry-aware surface distance: min over S of max_p ‖T_e p − T_g S p‖ (mm).
    ``sp`` = :func:`sym_points` (optional cache)."""
    pts = np.asarray(pts, float)
    sp = sym_points(pts, syms) if sp is None else sp
    Rg = np.asarray(R_g, float)
    q = (transform(R_e, t_e, pts) - np.asarray(t_g, float).reshape(1, 3)) @ Rg  # T_e p in the GT model frame
    return _min_over_syms(lambda si, pi: np.linalg.norm(sp[si][:, pi] - q[pi][None], axis=-1), len(sp), len(pts))


def mspd(R_e, t_e, R_g, t_g, K, pts, syms, sp=None) -> float:
    """Maximum symmetry-aware projection distance: min over S of max_p ‖π(T_e p) − π(T_g S p)‖ (px)."""
    pts = np.asarray(pts, float)
    sp = sym_points(pts, syms) if sp is None else sp
    K = np.asarray(K, float)
    pe_ = project_cam(K, transform(R_e, t_e, pts))[0]
    M = K @ np.asarray(R_g, float)
    c = K @ np.asarray(t_g, float).ravel()

    def dist(si, pi):
        uvw = sp[si][:, pi] @ M.T + c
        return np.linalg.norm(uvw[..., :2] / uvw[..., 2:3] - pe_[pi][None], axis=-1)

    return _min_over_syms(dist, len(sp), len(pts))


def corners(box) -> np.ndarray:
    """The 8 corners (8, 3) of an axis-aligned box given as its (min, max) rows (2, 3)."""
    lo, hi = np.asarray(box, float)
    return np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])


def projected_hull_box(K, R, t, box_corners) -> np.ndarray | None:
    """Image box (x0, y0, x1, y1), px, that holds the projection of every point of the model-frame box
    whose ``box_corners`` are given, posed by (R, t): a box in front of the camera (every corner z > 0) is
    convex and a perspective projection maps it into the convex hull of its projected corners. None when a
    corner is not in front (no bound then)."""
    c = np.asarray(box_corners, float) @ np.asarray(R, float).T + np.asarray(t, float).ravel()
    if (c[:, 2] <= 0).any():
        return None
    uvw = c @ np.asarray(K, float).T
    uv = uvw[:, :2] / uvw[:, 2:3]
    return np.concatenate([uv.min(axis=0), uv.max(axis=0)])


def box_gap(a, b) -> float:
    """Distance (px) between two image boxes (x0, y0, x1, y1); 0 when they touch or overlap."""
    dx = max(0.0, b[0] - a[2], a[0] - b[2])
    dy = max(0.0, b[1] - a[3], a[1] - b[3])
    return float(np.hypot(dx, dy))


def mssd_batch(R_e, t_e, R_g, t_g, pts, syms, chunk_points: int = 2_000_000) -> np.ndarray:
    """MSSD of N pose pairs at once. In the GT frame: e_S = max_p ‖A p + b − (R_S p + t_S)‖ with
    A = R_g^T R_e, b = R_g^T (t_e − t_g), so the symmetries and points are shared by all pairs."""
    pts = np.asarray(pts, float)
    Rs, ts = syms
    A = np.einsum("nji,njk->nik", R_g, R_e)  # R_g^T R_e
    b = np.einsum("nji,nj->ni", R_g, np.asarray(t_e) - np.asarray(t_g))
    sym_pts = np.einsum("sij,pj->spi", Rs, pts) + ts[:, None, :]  # (S, P, 3)
    out = np.empty(len(A))
    per = max(1, chunk_points // (len(Rs) * len(pts)))
    for i in range(0, len(A), per):
        Ap = np.einsum("nij,pj->npi", A[i:i + per], pts) + b[i:i + per, None, :]  # (n, P, 3)
        d = np.linalg.norm(Ap[:, None, :, :] - sym_pts[None], axis=-1)  # (n, S, P)
        out[i:i + per] = d.max(axis=2).min(axis=1)
    return out


def adi_batch(R_e, t_e, R_g, t_g, pts, tree: cKDTree | None = None) -> np.ndarray:
    """ADD-S of N pose pairs with one KD-tree query for all of them (see :func:`adi`)."""
    pts = np.asarray(pts, float)
    tree = tree or cKDTree(pts)
    A = np.matmul(np.transpose(R_e, (0, 2, 1)), R_g)  # R_e^T R_g
    b = np.einsum("nji,nj->ni", R_e, np.asarray(t_g) - np.asarray(t_e))  # R_e^T (t_g − t_e)
    q = np.matmul(A, pts.T) + b[:, :, None]  # (N, 3, P)
    d = tree.query(np.transpose(q, (0, 2, 1)).reshape(-1, 3), k=1, workers=-1)[0]
    return d.reshape(len(A), len(pts)).mean(axis=1)


def add_batch(R_e, t_e, R_g, t_g, pts) -> np.ndarray:
    pts = np.asarray(pts, float)
    D = np.asarray(R_e) - np.asarray(R_g)
    diff = np.matmul(D, pts.T) + (np.asarray(t_e) - np.asarray(t_g))[:, :, None]  # (N, 3, P)
    return np.sqrt(np.einsum("nip,nip->np", diff, diff)).mean(axis=1)


def overlapping_sphere_projections(radius: float, t1, t2) -> bool:
    """The toolkit's ``misc.overlapping_sphere_projections``: do the image discs of two spheres of
    ``radius`` (mm) centred at the camera-frame points ``t1``, ``t2`` (mm) overlap? Approximated as the
    toolkit does, in normalised image coordinates: ‖(x1/z1, y1/z1) − (x2/z2, y2/z2)‖ < r (1/z1 + 1/z2);
    False when a centre has z = 0. Independent of K."""
    t1, t2 = np.asarray(t1, float).ravel(), np.asarray(t2, float).ravel()
    if t1[2] == 0 or t2[2] == 0:
        return False
    d = np.linalg.norm(t1[:2] / t1[2] - t2[:2] / t2[2])
    return bool(d < radius * (1.0 / t1[2] + 1.0 / t2[2]))


def vsd(R_e, t_e, R_g, t_g, depth_test_mm, K, mesh, diameter: float, delta: float = 15.0,
        taus=tuple(np.arange(0.05, 0.51, 0.05)), normalized_by_diameter: bool = True,
        render_shift: float = 0.0) -> list[float]:
    """Visible surface discrepancy (toolkit ``vsd``, cost "step", visibility mode "bop19").

    ``mesh`` = (vertices mm, faces); both poses are rendered by the CPU rasteriser at the image size
    (only over the two projected boxes), distances compared where both are visible. ``render_shift``
    (px) is added to the principal point of the two renders only (depth-to-distance keeps K, as the
    toolkit's does): -0.5 emulates the toolkit's OpenGL renderers, which sample pixel i at u = i + 0.5
    where hwangmod (and the dataset's depth) sample at u = i (docs/format.md, "Pixel centres").
    """
    from hwangmod.bop.gt_info import depth_to_distance, visib_mask_depth_test
    from hwangmod.core.raster import rasterize

    H, W = depth_test_mm.shape
    K = np.asarray(K, float)
    v, f = mesh
    win = _window(K, W, H, [transform(R_e, t_e, v), transform(R_g, t_g, v)])
    if win is None:
        return [1.0] * len(taus)
    x0, y0, x1, y1 = win
    Kc = K.copy()
    Kc[0, 2] -= x0
    Kc[1, 2] -= y0
    w, h = x1 - x0 + 1, y1 - y0 + 1
    Kr = Kc.copy()
    Kr[:2, 2] += render_shift
    d_est, _ = rasterize(Kr, w, h, [(transform(R_e, t_e, v), f)])
    d_gt, _ = rasterize(Kr, w, h, [(transform(R_g, t_g, v), f)])
    dt = np.asarray(depth_test_mm, float)[y0:y1 + 1, x0:x1 + 1]
    dist_test, dist_gt, dist_est = (depth_to_distance(x, Kc) for x in (dt, d_gt, d_est))
    visib_gt = visib_mask_depth_test(dt, d_gt, Kc, delta)
    visib_est = visib_mask_depth_test(dt, d_est, Kc, delta) | (visib_gt & (dist_est > 0))
    inter, union = visib_gt & visib_est, visib_gt | visib_est
    n_union = int(union.sum())
    if n_union == 0:
        return [1.0] * len(taus)
    n_comp = n_union - int(inter.sum())
    dists = np.abs(dist_gt[inter] - dist_est[inter])
    if normalized_by_diameter:
        dists = dists / diameter
    return [float((np.count_nonzero(dists >= tau) + n_comp) / n_union) for tau in taus]


def _window(K, W, H, posed):
    """Pixel window (x0, y0, x1, y1), inclusive, covering the projected boxes of the camera-frame point
    sets ``posed`` plus one pixel, clipped to the image; None when nothing is in front or in the image."""
    bs = [b for b in (projected_box_cam(K, P) for P in posed) if b is not None]
    if not bs:
        return None
    b = np.array(bs)
    x0, x1 = max(0, int(np.floor(b[:, 0].min())) - 1), min(W - 1, int(np.ceil(b[:, 2].max())) + 1)
    y0, y1 = max(0, int(np.floor(b[:, 1].min())) - 1), min(H - 1, int(np.ceil(b[:, 3].max())) + 1)
    if x1 < x0 or y1 < y0:
        return None
    return x0, y0, x1, y1
