"""Where Cycles samples its data passes: the offset of the depth / object-index sample from the pixel centre.

Cycles writes the depth and object-index passes from each pixel's first sample only. That sample is not
jittered, but sits at the pixel filter's importance table looked up at 0.5, which is not exactly the
centre. This bench measures the offset per filter type and width by bisection: a large quad whose edge is
at u = 16 + delta (or v = 16 + delta) in a 32x32 image, 1 sample, and the question "does pixel 16 see
the quad?" for each delta (16 halvings of +-0.01 px, or until the pixels along the edge disagree:
that is float32 rounding of the ray position, the limit of what can be resolved). OpenCV axes: u right, v down.
Run: .venv/bin/python bench/label_offset.py
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from _common import report  # noqa: E402

W = H = 32
Z_MM = 500.0
CASES = [("blackman_harris", 0.01), ("blackman_harris", 1.5), ("gaussian", 0.01), ("gaussian", 1.5), ("box", 0.01),
         ("box", 1.0)]


def _renderer(pixel_filter, width):
    from hwangmod.render.blender import BlenderRenderer

    eng = BlenderRenderer({"pixel_filter": pixel_filter, "filter_width": width, "width": W, "height": H, "samples": 1,
                           "adaptive_threshold": 0.0, "denoiser": "none", "light_bounces": 0, "threads": 1,
                           "depth_scale": 0.1})
    eng.label_pass = False  # measure the filter's own data sample, not hwangmod's label render
    return eng


def _covered(eng, axis: str, delta: float, K) -> float:
    """Fraction of the pixels of column / row 16 that see a quad covering u (or v) > 16 + delta."""
    from hwangmod.bop.ply import MeshData
    from hwangmod.scene.assets import SceneAssets, Shape

    def back(u, v):
        return [(u - K[0, 2]) / K[0, 0] * Z_MM, (v - K[1, 2]) / K[1, 1] * Z_MM, Z_MM]

    e, far = 16 + delta, 50
    quad = ([back(e, -far), back(e, H + far), back(W + far, H + far), back(W + far, -far)] if axis == "u" else
            [back(-far, e), back(W + far, e), back(W + far, H + far), back(-far, H + far)])
    verts = np.array(quad)
    mesh = MeshData(verts, np.array([[0, 1, 2], [0, 2, 3]]), None)
    assets = SceneAssets({1: Shape("quad", "quad", mesh, 1e5, np.zeros((1, 4)), verts)}, {})
    sun = {"elevation_deg": 45.0, "azimuth_deg": 30.0, "strength": 3.0, "temperature_k": 5500, "color": [1, 1, 1]}
    view = {"R_w2c": np.eye(3), "t_w2c": np.zeros(3), "cycles_seed": 1}
    spec = {"image": {"width": W, "height": H, "K": K}, "occluders": [], "background": {"kind": "sky"},
            "fruits": [{"obj_id": 1, "R": np.eye(3), "t": np.zeros(3),
                        "appearance": {"hue_shift": 0.0, "value_scale": 1.0, "roughness": 0.5, "bump": 0.0}}],
            "lights": {"sun": sun, "sky_strength": 0.5, "points": []}, "views": [view]}
    eng.build(spec, assets)
    idx = eng.render_view(view)["index"]
    return float((idx[8:24, 16] if axis == "u" else idx[16, 8:24]).mean())


def offset(eng, axis: str, K, halvings: int = 16) -> tuple[float, float]:
    lo, hi = -0.01, 0.01  # the quad covers the pixel at lo, not at hi
    for _ in range(halvings):
        mid = (lo + hi) / 2
        c = _covered(eng, axis, mid, K)
        if c not in (0.0, 1.0):  # the pixels along the edge disagree: float32 rounding, the resolution limit
            return mid, (hi - lo) / 2
        lo, hi = (mid, hi) if c == 1.0 else (lo, mid)
    return (lo + hi) / 2, (hi - lo) / 2


def main():
    from hwangmod.core.geometry import intrinsics

    K = intrinsics(100.0, 100.0, (W - 1) / 2, (H - 1) / 2)
    rows = []
    for pixel_filter, width in CASES:
        eng = _renderer(pixel_filter, width)
        (du, eu), (dv, ev) = offset(eng, "u", K), offset(eng, "v", K)
        rows.append({"filter": pixel_filter, "width_px": width, "offset_u_px": f"{du:+.2e}", "offset_v_px": f"{dv:+.2e}",
                     "resolution_px": f"{max(eu, ev):.1e}"})
    report("label_offset", rows, {"image": [W, H], "halvings": 16})


if __name__ == "__main__":
    main()
