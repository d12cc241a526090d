"""The validator's rasteriser in C: :func:`raster_box`, the compiled twin of :func:`hwangmod.validate.spans.raster_box`.

Same contract and pixel rule (pixel (i, j) samples the image point (u, v) = (i, j), OpenCV; a pixel belongs to
a triangle when its centre lies inside or on an edge; triangles with a vertex at z <= near and zero-area
triangles are skipped; the nearest surface wins, by its screen-space plane of 1/z), computed a third way:
each triangle's box of pixel centres is tested with three edge functions, in one C loop over all
triangles. Neither this nor the span rasteriser is :mod:`hwangmod.core.raster` (the writer's); the tests
hold all three equal pixel for pixel. About 2.8x faster than the numpy spans per 640x480 fruit (measured
0.45 against 1.27 ms of CPU per instance, docs/benchmarks.md); OpenCV's ``fillPoly`` over the same
triangles in one call took 2.2 ms for the silhouette alone (it draws every edge as a line first) and
gives no depth, so it is not used.

Built on first use in each process with the system C compiler (``$CC``, else Python's, else ``cc``;
``-O2 -ffp-contract=off``) into a private temporary folder (``tempfile.mkdtemp``: mode 0700, removed at
exit) and loaded with ctypes. Nothing is cached between processes, so no file that another user could
have written is ever loaded. Where no compiler works, :func:`raster_box` is the numpy span rasteriser
(the same pixels, slower) and :func:`status` says why. Worker processes forked by the validator inherit
the loaded kernel.

Units: vertices in the camera frame (any length unit, z > 0 in front), depth in that unit.
"""

from __future__ import annotations

import atexit
import ctypes
import os
import shutil
import subprocess
import sysconfig
import tempfile
from pathlib import Path

import numpy as np

from hwangmod.validate import spans

SOURCE = r"""
#include <math.h>
#include <stdint.h>

/* best: (h * w) doubles, zero on entry; out: planar depth (0 = no surface). cull != 0: keep a face only
   when cull * (its image-space signed area) < 0 (the camera-facing faces of a closed mesh). */
void zb_raster(const double *uv, const double *z, const int64_t *f, int64_t m, int64_t w, int64_t h,
               double near, int64_t cull, double *best)
{
    for (int64_t k = 0; k < m; k++) {
        int64_t a = f[3 * k], b = f[3 * k + 1], c = f[3 * k + 2];
        double za = z[a], zb = z[b], zc = z[c];
        if (!(za > near && zb > near && zc > near)) continue;
        double u0 = uv[2 * a], v0 = uv[2 * a + 1], u1 = uv[2 * b], v1 = uv[2 * b + 1];
        double u2 = uv[2 * c], v2 = uv[2 * c + 1];
        double area = (u1 - u0) * (v2 - v0) - (u2 - u0) * (v1 - v0);
        if (area == 0 || (cull != 0 && (double)cull * area >= 0)) continue;
        double x0f = ceil(fmin(u0, fmin(u1, u2))), x1f = floor(fmax(u0, fmax(u1, u2)));
        double y0f = ceil(fmin(v0, fmin(v1, v2))), y1f = floor(fmax(v0, fmax(v1, v2)));
        if (x0f < 0) x0f = 0;
        if (y0f < 0) y0f = 0;
        if (x1f > (double)(w - 1)) x1f = (double)(w - 1);
        if (y1f > (double)(h - 1)) y1f = (double)(h - 1);
        if (x1f < x0f || y1f < y0f) continue;
        double iz0 = 1.0 / za, iz1 = 1.0 / zb, iz2 = 1.0 / zc, d1 = iz1 - iz0, d2 = iz2 - iz0;
        double A = (d1 * (v2 - v0) - d2 * (v1 - v0)) / area;
        double B = ((u1 - u0) * d2 - (u2 - u0) * d1) / area;
        double C = iz0 - A * u0 - B * v0, s = area > 0 ? 1.0 : -1.0;
        for (int64_t y = (int64_t)y0f; y <= (int64_t)y1f; y++) {
            double py = (double)y;
            for (int64_t x = (int64_t)x0f; x <= (int64_t)x1f; x++) {
                double px = (double)x;
                double e0 = s * ((u1 - px) * (v2 - py) - (u2 - px) * (v1 - py));
                double e1 = s * ((u2 - px) * (v0 - py) - (u0 - px) * (v2 - py));
                double e2 = s * ((u0 - px) * (v1 - py) - (u1 - px) * (v0 - py));
                if (e0 >= 0 && e1 >= 0 && e2 >= 0) {
                    double iz = A * px + B * py + C;
                    if (iz > best[y * w + x]) best[y * w + x] = iz;
                }
            }
        }
    }
    for (int64_t i = 0; i < w * h; i++)
        if (best[i] > 0) best[i] = 1.0 / best[i];
}
"""
OPTIONS = ("-O2", "-shared", "-fPIC", "-ffp-contract=off")
_STATE: dict = {}


def _compiler() -> str:
    return os.environ.get("CC") or (sysconfig.get_config_var("CC") or "cc").split()[0]


def _build() -> ctypes.CDLL:
    """Compile :data:`SOURCE` into a fresh private temporary folder (removed at exit) and load it."""
    tmp = tempfile.mkdtemp(prefix="hwangmod-zbuffer-")  # 0700: only this user can write there
    # removed at exit, not now: a deleted library's reused inode could hand it to a later dlopen
    atexit.register(shutil.rmtree, tmp, True)
    src, lib = Path(tmp) / "zbuffer.c", Path(tmp) / f"zbuffer{sysconfig.get_config_var('SHLIB_SUFFIX') or '.so'}"
    src.write_text(SOURCE, encoding="utf-8")
    subprocess.run([_compiler(), *OPTIONS, "-o", str(lib), str(src), "-lm"], check=True, capture_output=True,
                   timeout=120)
    return ctypes.CDLL(str(lib))


def load():
    """The compiled ``zb_raster`` (a ctypes function), or None where it cannot be built or loaded
    (:func:`status` says why). Built once per process."""
    if "fn" not in _STATE:
        fn = None
        try:
            fn = _build().zb_raster
            fn.restype = None
            fn.argtypes = [ctypes.c_void_p] * 3 + [ctypes.c_int64] * 3 + [ctypes.c_double, ctypes.c_int64,
                                                                          ctypes.c_void_p]
            _STATE["status"] = "compiled C kernel"
        except (OSError, AttributeError, subprocess.SubprocessError, ValueError) as err:
            detail = (getattr(err, "stderr", b"") or b"").decode(errors="replace")[:200]
            _STATE["status"] = f"numpy spans (no C kernel: {err} {detail})".strip()
            fn = None
        _STATE["fn"] = fn
    return _STATE["fn"]


def status() -> str:
    """Which rasteriser :func:`raster_box` uses, and why."""
    load()
    return _STATE["status"]


def raster_box(uv, z, faces, width: int, height: int, near: float = 1e-6, cull: int = 0) -> np.ndarray:
    """Planar depth (height, width) float64 of the nearest surface, 0 where the mesh covers no pixel
    centre: :func:`hwangmod.validate.spans.raster_box`'s arguments and result, in C where it is built."""
    fn = load()
    if fn is None:
        return spans.raster_box(uv, z, faces, width, height, near, cull)
    uv = np.ascontiguousarray(uv, np.float64)
    z = np.ascontiguousarray(z, np.float64)
    f = np.ascontiguousarray(faces, np.int64)
    best = np.zeros(int(width) * int(height))
    if len(f) and width > 0 and height > 0:
        fn(uv.ctypes.data, z.ctypes.data, f.ctypes.data, len(f), int(width), int(height), float(near), int(cull),
           best.ctypes.data)
    return best.reshape(int(height), int(width))
