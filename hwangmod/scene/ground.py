"""A procedural orchard ground (pure numpy): a gently uneven grid with soil, grass and leaf-litter colours.

Generator (JSON-able, see :class:`hwangmod.scene.spec.GroundGenerator`): ``seed``, ``extent_mm`` [x0, x1,
y0, y1] (world-aligned rectangle, mm), ``cell_mm`` (grid spacing), ``relief_mm`` (height amplitude). The
mesh lies in the occluder's own frame, Z up, heights around z = 0; fronts (winding) face +Z.
"""

from __future__ import annotations

import json
from functools import lru_cache

import numpy as np

from hwangmod.bop.ply import MeshData

SOIL_RGB = np.array([104, 84, 62])
GRASS_RGB = np.array([78, 104, 46])
LITTER_RGB = np.array([120, 104, 60])


def _value_noise(rng, x, y, scale_mm):
    """Smooth noise in [0, 1]: bilinear interpolation of a random lattice of spacing ``scale_mm``."""
    gx, gy = x / scale_mm, y / scale_mm
    x0, y0 = np.floor(gx.min()), np.floor(gy.min())
    nx, ny = int(np.ceil(gx.max() - x0)) + 2, int(np.ceil(gy.max() - y0)) + 2
    lat = rng.random((ny, nx))
    fx, fy = gx - x0, gy - y0
    ix, iy = fx.astype(int), fy.astype(int)
    tx, ty = fx - ix, fy - iy
    tx, ty = tx * tx * (3 - 2 * tx), ty * ty * (3 - 2 * ty)
    a = lat[iy, ix] * (1 - tx) + lat[iy, ix + 1] * tx
    b = lat[iy + 1, ix] * (1 - tx) + lat[iy + 1, ix + 1] * tx
    return a * (1 - ty) + b * ty


def ground_mesh(gen: dict) -> MeshData:
    return _ground(json.dumps(gen, sort_keys=True))


@lru_cache(maxsize=8)
def _ground(gen_json: str) -> MeshData:
    g = json.loads(gen_json)
    rng = np.random.default_rng([int(g["seed"]), 5])
    x0, x1, y0, y1 = g["extent_mm"]
    c = g["cell_mm"]
    xs = np.linspace(x0, x1, max(2, int(round((x1 - x0) / c)) + 1))
    ys = np.linspace(y0, y1, max(2, int(round((y1 - y0) / c)) + 1))
    X, Y = np.meshgrid(xs, ys)
    Z = (_value_noise(rng, X, Y, 1500.0) - 0.5) * g["relief_mm"] + (_value_noise(rng, X, Y, 400.0) - 0.5) * g["relief_mm"] / 3
    v = np.c_[X.ravel(), Y.ravel(), Z.ravel()]
    nx = len(xs)
    i = np.arange(len(ys) - 1)[:, None] * nx + np.arange(nx - 1)[None]
    i = i.ravel()
    f = np.concatenate([np.c_[i, i + 1, i + nx + 1], np.c_[i, i + nx + 1, i + nx]])
    grass = _value_noise(rng, X, Y, 900.0).ravel()[:, None]
    litter = _value_noise(rng, X, Y, 250.0).ravel()[:, None]
    col = SOIL_RGB + np.clip(grass * 2 - 0.9, 0, 1) * (GRASS_RGB - SOIL_RGB)
    col = col + np.clip(litter * 3 - 2.1, 0, 1) * (LITTER_RGB - col)
    col = col * rng.uniform(0.9, 1.1, (len(v), 1))
    return MeshData(v, f, np.clip(col, 0, 255).astype(np.uint8))
