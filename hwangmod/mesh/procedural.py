"""Procedural citrus, leaves and branches (millimetres, vertex colours), deterministic per seed.

* citrus: oblate spheroid (50-90 mm), low-frequency shape variation, oil-gland dimples, stem scar at +Z,
  colour ramp green -> yellow -> orange by ripeness with mottling; ``scan_artifacts`` turns it into a
  raw-looking scan (dense, noisy, holes, duplicate vertices, fragments, offset, rotation, metres).
* leaf: elliptic blade along +X with a bent midrib, thickness, petiole at the origin, two-sided colour.
* branch: tapered, curved tube along +Z from the origin.
"""

from __future__ import annotations

import colorsys

import numpy as np
from scipy.spatial import cKDTree

from hwangmod.bop.ply import MeshData, vertex_normals
from hwangmod.core import exact
from hwangmod.core.geometry import random_rotation


def _icosphere(subdivisions: int):
    import trimesh

    s = trimesh.creation.icosphere(subdivisions=subdivisions)
    return np.asarray(s.vertices, np.float64), np.asarray(s.faces, np.int64)


def parse_ripeness(value) -> float:
    if isinstance(value, str):
        v = value.strip().lower()
        if v in ("ripe", "red"):
            return 1.0
        if v in ("unripe", "green"):
            return 0.0
        value = float(v)
    r = float(value)
    if not 0.0 <= r <= 1.0:
        raise ValueError(f"ripeness must be ripe, unripe or within 0..1, got {value}")
    return r


def peel_rgb(ripeness: float, n: int, mottle: np.ndarray) -> np.ndarray:
    """Peel colour per vertex: hue 95 deg (green) -> 55 (yellow) -> 28 (orange) as ripeness goes 0 -> 1."""
    hue = np.interp(ripeness, [0.0, 0.6, 1.0], [95.0, 55.0, 28.0]) + 8.0 * mottle
    sat = np.clip(0.85 - 0.1 * np.abs(mottle), 0, 1)
    val = np.clip(np.interp(ripeness, [0, 1], [0.55, 0.92]) + 0.08 * mottle, 0, 1)
    hue = np.broadcast_to(hue, (n,))
    rgb = np.array([colorsys.hsv_to_rgb(h / 360.0, s, v) for h, s, v in zip(hue, sat, val)])
    return np.clip(rgb * 255 + 0.5, 0, 255).astype(np.uint8)


def citrus(ripeness=1.0, seed: int = 0, subdivisions: int = 5, diameter_mm: float | None = None) -> MeshData:
    """A citrus fruit centred at the origin, stem at +Z, in mm."""
    r = parse_ripeness(ripeness)
    rng = np.random.default_rng(seed)
    u, f = _icosphere(subdivisions)  # unit directions
    d = diameter_mm or rng.uniform(60.0, 85.0) if r > 0.5 else diameter_mm or rng.uniform(50.0, 75.0)
    radius = d / 2.0
    oblate = rng.uniform(0.82, 0.95)
    # low-frequency lumps: a few random cosine lobes
    lumps = np.zeros(len(u))
    for _ in range(4):
        k = rng.normal(size=3)
        lumps += rng.uniform(0.005, 0.02) * exact.cos(rng.uniform(1, 3) * exact.mm(u, k) + rng.uniform(0, 2 * np.pi))
    # oil-gland dimples: many small depressions at random points on the sphere
    glands = rng.normal(size=(int(6000 * (radius / 35) ** 2), 3))
    glands /= exact.norm(glands, axis=1, keepdims=True)
    dist, _ = cKDTree(glands).query(u)
    sigma = 0.9 / radius  # ~0.9 mm dimple radius, in unit-sphere chord units
    dimple = -0.35 / radius * exact.exp(-((dist / sigma) ** 2))
    # stem scar: a shallow depression of ~5 mm radius at +Z
    polar = exact.arccos(np.clip(u[:, 2], -1, 1))
    scar_r = 5.0 / radius
    scar = -1.5 / radius * exact.exp(-((polar / scar_r) ** 2))
    rad = radius * (1.0 + lumps + dimple + scar)
    v = u * rad[:, None] * np.array([1.0, 1.0, oblate])
    # colour: peel ramp + mottling, darker glands, green-brown calyx at the stem
    mottle = np.zeros(len(u))
    for _ in range(3):
        k = rng.normal(size=3) * rng.uniform(1.5, 4.0)
        mottle += exact.sin(exact.mm(u, k) + rng.uniform(0, 2 * np.pi)) / 3.0
    rgb = peel_rgb(r, len(u), mottle).astype(np.float64)
    rgb *= (1.0 + 2.0 * dimple * radius / 0.35 * 0.15)[:, None]
    calyx = exact.exp(-((polar / (scar_r * 0.8)) ** 2))[:, None]
    rgb = rgb * (1 - calyx) + np.array([90.0, 95.0, 40.0]) * calyx
    colors = np.clip(rgb, 0, 255).astype(np.uint8)
    v -= (v.min(0) + v.max(0)) / 2  # origin at the bbox centre
    return MeshData(v, f, colors, vertex_normals(v, f))


def add_scan_artifacts(mesh: MeshData, seed: int = 0) -> MeshData:
    """Make a clean mesh look like a raw turntable scan: noise, holes, duplicate vertices, fragments,
    an arbitrary rotation and offset, and metres instead of millimetres."""
    rng = np.random.default_rng(seed + 7919)
    v, f, c = mesh.vertices.copy(), mesh.faces.copy(), mesh.colors
    size = float((v.max(0) - v.min(0)).max())
    v += rng.normal(scale=0.08, size=v.shape)  # scanner noise (mm)
    # holes: drop faces within a few random caps (e.g. the turntable contact)
    centres = v[f].mean(1)
    drop = np.zeros(len(f), bool)
    for _ in range(3):
        p = v[rng.integers(len(v))]
        drop |= exact.norm(centres - p, axis=1) < rng.uniform(0.03, 0.06) * size
    f = f[~drop]
    # duplicate vertices: give a patch of faces its own copies of their vertices
    patch = np.flatnonzero(exact.norm(v[f].mean(1) - v[rng.integers(len(v))], axis=1) < 0.15 * size)
    if patch.size:
        old = f[patch].ravel()
        new = np.arange(len(v), len(v) + old.size)
        v = np.vstack([v, v[old]])
        c = np.vstack([c, c[old]]) if c is not None else None
        f[patch] = new.reshape(-1, 3)
    # floating fragments: small noisy blobs beside the fruit
    import trimesh

    for _ in range(4):
        blob = trimesh.creation.icosphere(subdivisions=1, radius=rng.uniform(0.5, 2.0))
        bv = np.asarray(blob.vertices) + v.mean(0) + rng.uniform(0.55, 0.8) * size * _unit(rng)
        f = np.vstack([f, np.asarray(blob.faces) + len(v)])
        v = np.vstack([v, bv])
        if c is not None:
            c = np.vstack([c, np.full((len(bv), 3), 128, np.uint8)])
    # arbitrary pose, metres
    R = random_rotation(rng)
    v = (exact.mm(v, R.T) + rng.uniform(-200, 200, 3)) / 1000.0
    return MeshData(v, f, c, None)


def _unit(rng):
    x = rng.normal(size=3)
    return x / exact.norm(x)


def citrus_scan(ripeness=1.0, seed: int = 0, subdivisions: int = 7) -> MeshData:
    """A raw-looking scan (>= 200k faces at the default subdivision 7)."""
    return add_scan_artifacts(citrus(ripeness, seed, subdivisions=subdivisions), seed)


def leaf(seed: int = 0, length_mm: float | None = None, nu: int = 24, nv: int = 9) -> MeshData:
    """A citrus leaf: blade along +X from the petiole at the origin, upper side +Z (darker, glossy green)."""
    rng = np.random.default_rng(seed)
    L = length_mm or rng.uniform(70.0, 110.0)
    W = L * rng.uniform(0.38, 0.5)
    pet = L * 0.12
    thick = 0.35
    s = np.linspace(0, 1, nu)
    t = np.linspace(-1, 1, nv)
    S, T = np.meshgrid(s, t, indexing="ij")
    half_w = 0.5 * W * exact.power(exact.sin(np.pi * S), 0.8) * (1 - 0.25 * S)
    x = pet + S * L
    y = T * half_w
    z = rng.uniform(0.1, 0.35) * L * S**2 - rng.uniform(0.02, 0.08) * L * (1 - T**2) * exact.sin(np.pi * S)
    top = np.stack([x, y, z + thick / 2], -1).reshape(-1, 3)
    bot = np.stack([x, y, z - thick / 2], -1).reshape(-1, 3)
    idx = np.arange(nu * nv).reshape(nu, nv)
    q = np.stack([idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]], -1).reshape(-1, 4)
    ft = np.vstack([q[:, [0, 1, 2]], q[:, [0, 2, 3]]])
    fb = ft[:, ::-1] + nu * nv
    # stitch the rim (both long edges; the ends have zero width)
    rim = []
    for j in (0, nv - 1):
        e = idx[:, j]
        a, b = e[:-1], e[1:]
        quads = np.stack([a, b, b + nu * nv, a + nu * nv], -1)
        tri = np.vstack([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])
        rim.append(tri if j == nv - 1 else tri[:, ::-1])
    v = np.vstack([top, bot])
    f = np.vstack([ft, fb] + rim)
    base = np.array(colorsys.hsv_to_rgb(rng.uniform(0.26, 0.33), 0.75, rng.uniform(0.3, 0.45)))
    under = np.array(colorsys.hsv_to_rgb(rng.uniform(0.2, 0.26), 0.55, rng.uniform(0.5, 0.62)))
    colors = np.vstack([np.tile(base, (len(top), 1)), np.tile(under, (len(bot), 1))])
    colors = np.clip(colors * 255 + rng.normal(0, 4, colors.shape), 0, 255).astype(np.uint8)
    blade = MeshData(v, f, colors)
    stalk = branch(seed=seed + 1, length_mm=pet + 2.0, r0=1.1, r1=0.8, bend=0.0, segments=4, sides=6)
    stalk.vertices = stalk.vertices[:, [2, 1, 0]]  # swap x and z: along +X (a reflection, so flip faces)
    stalk.faces = stalk.faces[:, ::-1]
    return merge([blade, stalk])


def branch(seed: int = 0, length_mm: float | None = None, r0: float | None = None, r1: float | None = None,
           bend: float | None = None, segments: int = 16, sides: int = 10) -> MeshData:
    """A tapered, curved branch segment from the origin along +Z (bark brown to grey-green)."""
    rng = np.random.default_rng(seed)
    L = length_mm or rng.uniform(120.0, 260.0)
    r0 = r0 or rng.uniform(4.0, 8.0)
    r1 = r1 or r0 * rng.uniform(0.45, 0.75)
    bend = rng.uniform(0.05, 0.2) if bend is None else bend
    s = np.linspace(0, 1, segments + 1)
    centre = np.stack([bend * L * s**2, np.zeros_like(s), L * s], -1)
    tang = np.gradient(centre, axis=0)
    tang /= exact.norm(tang, axis=1, keepdims=True)
    side = np.array([0.0, 1.0, 0.0])
    n1 = exact.cross(side, tang)
    n1 /= exact.norm(n1, axis=1, keepdims=True)
    n2 = exact.cross(tang, n1)
    ang = np.linspace(0, 2 * np.pi, sides, endpoint=False)
    rad = r0 + (r1 - r0) * s
    ring = centre[:, None] + rad[:, None, None] * (exact.cos(ang)[None, :, None] * n1[:, None] + exact.sin(ang)[None, :, None] * n2[:, None])
    v = ring.reshape(-1, 3)
    idx = np.arange(len(v)).reshape(segments + 1, sides)
    nxt = np.roll(idx, -1, axis=1)
    a, b, c2, d = idx[:-1], nxt[:-1], nxt[1:], idx[1:]
    f = np.vstack([np.stack([a, b, c2], -1).reshape(-1, 3), np.stack([a, c2, d], -1).reshape(-1, 3)])
    caps_v = np.array([centre[0], centre[-1]])
    c0, c1 = len(v), len(v) + 1
    cap0 = np.stack([np.full(sides, c0), nxt[0], idx[0]], -1)
    cap1 = np.stack([np.full(sides, c1), idx[-1], nxt[-1]], -1)
    v = np.vstack([v, caps_v])
    f = np.vstack([f, cap0, cap1])
    bark = np.array(colorsys.hsv_to_rgb(rng.uniform(0.07, 0.14), rng.uniform(0.35, 0.55), rng.uniform(0.25, 0.4)))
    colors = np.clip(np.tile(bark, (len(v), 1)) * 255 + rng.normal(0, 6, (len(v), 3)), 0, 255).astype(np.uint8)
    return MeshData(v, f, colors)


def merge(meshes) -> MeshData:
    vs, fs, cs, off = [], [], [], 0
    for m in meshes:
        vs.append(m.vertices)
        fs.append(m.faces + off)
        cs.append(m.colors if m.colors is not None else np.full((len(m.vertices), 3), 128, np.uint8))
        off += len(m.vertices)
    v, f = np.vstack(vs), np.vstack(fs)
    return MeshData(v, f, np.vstack(cs), vertex_normals(v, f))
