"""The citrus peel's Cycles node tree: colour from the ripeness index, micro-relief, blemishes, calyx, stem.

Everything here is shading (colour, roughness, bump normal): the geometry, hence every label, is the
model's. Coordinates are the object's own (metres, model frame: centred, stem scar at +Z), so the
pattern is fixed to the fruit and differs per instance through ``appearance["peel_seed"]``.

* Colour: the model's vertex colour (attribute ``Col``, linear in the shader) split into hue / saturation /
  value; the hue is replaced by the ripeness index's hue (:func:`ripeness_hue`, the ramp of
  :func:`hwangmod.mesh.procedural.peel_rgb`: 95 deg green at r = 0, 55 at 0.6, 28 orange at 1) plus the
  instance's hue shift and a low-frequency mottle; saturation and value (the model's mottling and darker
  glands) are kept, value rescaled to the ripeness's brightness (0.55 .. 0.92).
* Micro-relief: oil-gland dimples, a voronoi cell pattern at the gland spacing (``gland_mm``, ~1 mm) as a
  bump, on top of the model's own dimples and the fine noise bump.
* Blemishes: sparse brownish spots (``blemish`` coverage), a pale russet wind scar streak (``wind_scar``),
  a dark sooty-mould smudge (``sooty_mould``).
* Calyx and stem: a five-pointed dark-green star of radius ``calyx_mm`` around the +Z pole, with a
  brown-green stem stub at its centre.

Cost (issue 31): the tree is split by two Mix Shader nodes whose factor is exactly 0 or 1, so Cycles skips
the nodes only the unused branch needs. The calyx/stem maths run only in a cap of radius ``calyx_mm`` + 3 mm
around the pole (outside it they are exactly 0, so camera rays shade bit for bit as one tree would), and
the micro-relief bump (three evaluations of the gland voronoi and the fine noise per hit) and the calyx
run only for camera rays: indirect bounces that hit a fruit see its colour, blemishes and roughness on the
smooth normal. Measured on the issue's volume job: the peel cost ~20 % of the CPU time per image before.
:data:`NOISE_DETAIL`, :data:`INDIRECT_COLOR` and :data:`FINE_RELIEF` are cheaper settings, measured and not
taken (defaults keep today's look): they save ~1 % of a volume image's render instructions
(bench/instructions.py; the fruit cover ~7 % of the pixels, the background dome was the larger cost).
"""

from __future__ import annotations

import colorsys

import numpy as np

M_PER_MM = 1e-3
HUE_RAMP = ([0.0, 0.6, 1.0], [95.0, 55.0, 28.0])  # as hwangmod.mesh.procedural.peel_rgb, degrees
VALUE_RAMP = ([0.0, 1.0], [0.55, 0.92])
BLEMISH_RGB = (0.20, 0.11, 0.04)
SCAR_RGB = (0.50, 0.42, 0.28)
SOOTY_RGB = (0.035, 0.035, 0.03)
CALYX_RGB = (0.07, 0.16, 0.03)
STEM_RGB = (0.20, 0.17, 0.07)
BUMP_DISTANCE_M = 0.0003
# The calyx/stem branch covers the calyx radius plus this margin (m), so the bump's offset lookups near the
# star's rim (a fraction of a pixel footprint) stay inside the branch that computes the calyx.
CAP_MARGIN_M = 0.003
# Non-camera rays (indirect bounces) see the peel's colour and roughness without the micro-relief bump and
# the calyx: the bump costs three evaluations of the gland pattern per hit, and neither shows in
# indirect light. Camera rays are shaded exactly as without the branch.
DETAIL_FOR_CAMERA_RAYS_ONLY = True
# The oil-gland relief: "analytic" tilts the normal by the voronoi's gradient in closed form (one voronoi
# evaluation per hit), "bump" feeds the voronoi distance into the Bump node (three evaluations).
GLAND_NORMAL = "analytic"
# Octaves of each noise (Cycles' Detail: detail + 1 octaves). Pixel footprint on the volume job is 0.5-1 mm.
NOISE_DETAIL = {"mottle": 3.0, "spots": 4.0, "fine": 2.0, "scar": 3.0, "soot": 5.0}
# What indirect rays (bounces) see of the colour: "full" (mottle, spots, scar, soot: the camera's) or "base"
# (the ripeness colour over the model's mottling, no procedural noise: the noises then run for camera rays only).
INDIRECT_COLOR = "full"
# The fine relief on top of the glands: "noise" (Cycles' Bump node on a noise at 900 / m: three noise
# evaluations per hit) or "cells" (a per-gland random depth from the same voronoi: no extra texture lookup).
FINE_RELIEF = "noise"
DEFAULTS = {"ripeness": None, "peel_seed": 0.0, "gland_mm": 1.0, "blemish": 0.0, "wind_scar": 0.0,
            "sooty_mould": 0.0, "calyx_mm": 4.5}


def _linear(c: float) -> float:
    """sRGB component -> linear (the shader works on linear colour; vertex colours are stored as sRGB)."""
    return c / 12.92 if c <= 0.04045 else ((c + 0.055) / 1.055) ** 2.4


def ripeness_hue(r: float) -> float:
    """Hue (fraction of the circle) of ripeness ``r`` in *linear* RGB: the ramp's sRGB hue (as the models'
    vertex colours, saturation 0.85) converted, so the displayed (sRGB) hue follows the ramp."""
    rgb = colorsys.hsv_to_rgb(float(np.interp(r, *HUE_RAMP)) / 360.0, 0.85, ripeness_value(r))
    return colorsys.rgb_to_hsv(*(_linear(c) for c in rgb))[0]


def ripeness_value(r: float) -> float:
    """HSV value of ripeness ``r`` (before mottling)."""
    return float(np.interp(r, *VALUE_RAMP))


class _Tree:
    """Small helpers over a node tree: nodes with inputs set, links, maths."""

    def __init__(self, nt):
        self.nt = nt

    def node(self, kind, **inputs):
        n = self.nt.nodes.new(kind)
        for k, v in inputs.items():
            n.inputs[k].default_value = v
        return n

    def link(self, a, b):
        self.nt.links.new(a, b)

    def math(self, op, a, b=0.0, clamp=False):
        n = self.nt.nodes.new("ShaderNodeMath")
        n.operation, n.use_clamp = op, clamp
        for i, x in enumerate((a, b)):
            if isinstance(x, (int, float)):
                n.inputs[i].default_value = float(x)
            else:
                self.link(x, n.inputs[i])
        return n.outputs[0]

    def smooth(self, x, lo, hi, out_lo=0.0, out_hi=1.0):
        """Smoothstep of ``x`` from [lo, hi] to [out_lo, out_hi], clamped."""
        n = self.nt.nodes.new("ShaderNodeMapRange")
        n.interpolation_type = "SMOOTHSTEP"
        n.clamp = True
        self.link(x, n.inputs["Value"])
        for k, v in (("From Min", lo), ("From Max", hi), ("To Min", out_lo), ("To Max", out_hi)):
            n.inputs[k].default_value = v
        return n.outputs["Result"]

    def mix(self, fac, a, rgb):
        """Colour ``a`` (socket) mixed towards the constant ``rgb`` by ``fac`` (socket)."""
        n = self.nt.nodes.new("ShaderNodeMix")
        n.data_type = "RGBA"
        ins = [s for s in n.inputs if s.type == "RGBA"]
        self.link(fac, n.inputs[0])
        self.link(a, ins[0])
        ins[1].default_value = (*rgb, 1.0)
        return [s for s in n.outputs if s.type == "RGBA"][0]

    def bump(self, height, strength, normal=None):
        """The bump normal of ``height`` (BUMP_DISTANCE_M m of relief per unit, Cycles' Bump node) on
        ``normal`` (socket; default the shading normal)."""
        n = self.node("ShaderNodeBump", Strength=strength, Distance=BUMP_DISTANCE_M)
        self.link(height, n.inputs["Height"])
        if normal is not None:
            self.link(normal, n.inputs["Normal"])
        return n.outputs["Normal"]

    def vmath(self, op, a, b=None, scale=None):
        n = self.nt.nodes.new("ShaderNodeVectorMath")
        n.operation = op
        for i, x in enumerate((a, b)):
            if x is not None:
                self.link(x, n.inputs[i])
        if scale is not None:
            self.link(scale, n.inputs["Scale"]) if not isinstance(scale, (int, float)) else \
                setattr(n.inputs["Scale"], "default_value", float(scale))
        return n.outputs["Value" if op == "DOT_PRODUCT" else "Vector"]

    def gland_normal(self, p, vor, grad, strength):
        """The shading normal tilted by the height ``grad`` (per m; a number or a socket) x |p - nearest cell
        point| as Cycles'
        Bump node of that height would tilt it (N' = normalize(N - BUMP_DISTANCE_M x surface gradient),
        blended by ``strength``), from the gradient in closed form: the voronoi is evaluated once, not at
        the bump's three points. The gradient is radial from the cell point, turned object -> world (fruit
        matrices are rotations) and projected onto the tangent plane."""
        d = self.vmath("NORMALIZE", self.vmath("SUBTRACT", p, vor.outputs["Position"]))
        tr = self.nt.nodes.new("ShaderNodeVectorTransform")
        tr.vector_type, tr.convert_from, tr.convert_to = "VECTOR", "OBJECT", "WORLD"
        self.link(d, tr.inputs["Vector"])
        n = self.node("ShaderNodeNewGeometry").outputs["Normal"]
        g = tr.outputs["Vector"]
        g_t = self.vmath("SUBTRACT", g, self.vmath("SCALE", n, scale=self.vmath("DOT_PRODUCT", g, n)))
        k = BUMP_DISTANCE_M * grad if isinstance(grad, (int, float)) else self.math("MULTIPLY", grad, BUMP_DISTANCE_M)
        tilted = self.vmath("NORMALIZE", self.vmath("SUBTRACT", n, self.vmath("SCALE", g_t, scale=k)))
        return self.vmath("NORMALIZE", self.vmath("ADD", self.vmath("SCALE", tilted, scale=strength),
                                                  self.vmath("SCALE", n, scale=1.0 - strength)))

    def bsdf(self, color, rough, normal=None):
        """A principled BSDF of base colour ``color`` and roughness ``rough`` (sockets), optional normal."""
        n = self.node("ShaderNodeBsdfPrincipled")
        self.link(color, n.inputs["Base Color"])
        self.link(rough, n.inputs["Roughness"])
        if normal is not None:
            self.link(normal, n.inputs["Normal"])
        return n.outputs["BSDF"]

    def mix_shader(self, fac, a, b):
        """Shader ``a`` where ``fac`` is 0, ``b`` where it is 1: Cycles evaluates the nodes only one branch
        uses just where that branch's weight is non-zero."""
        n = self.node("ShaderNodeMixShader")
        self.link(fac, n.inputs["Fac"])
        self.link(a, n.inputs[1])
        self.link(b, n.inputs[2])
        return n.outputs["Shader"]

    def noise(self, vec, scale, detail=2.0):
        n = self.node("ShaderNodeTexNoise", Scale=scale, Detail=detail)
        self.link(vec, n.inputs["Vector"])
        return n.outputs["Fac"]


def build(nt, out, app: dict) -> None:
    """Fill node tree ``nt`` (its output node ``out``) with the peel of appearance ``app``."""
    a = {**DEFAULTS, **app}
    t = _Tree(nt)
    coord = t.node("ShaderNodeTexCoord").outputs["Object"]
    mapping = t.node("ShaderNodeMapping")
    s0 = a["peel_seed"] * M_PER_MM  # 0..1 m: keeps the texture coordinates float32-exact
    mapping.inputs["Location"].default_value = (s0, 0.37 * s0, 0.0)
    t.link(coord, mapping.inputs["Vector"])
    p = mapping.outputs["Vector"]  # object coordinates (m), shifted per instance for the textures
    col = t.node("ShaderNodeVertexColor")
    col.layer_name = "Col"
    sep = t.node("ShaderNodeSeparateColor")
    sep.mode = "HSV"
    t.link(col.outputs["Color"], sep.inputs["Color"])
    comb = t.node("ShaderNodeCombineColor")
    comb.mode = "HSV"
    if a["ripeness"] is None:  # an older spec: the model's own hue, shifted
        hue = t.math("ADD", sep.outputs[0], a["hue_shift"])
        val = t.math("MULTIPLY", sep.outputs[2], a["value_scale"])
    else:
        mottle = t.math("MULTIPLY", t.math("SUBTRACT", t.noise(p, 25.0, NOISE_DETAIL["mottle"]), 0.5), 0.06)
        hue = t.math("ADD", mottle, ripeness_hue(a["ripeness"]) + a["hue_shift"])
        base = float(a.get("model_value") or ripeness_value(a["ripeness"]))  # the model's mean sRGB value
        gain = a["value_scale"] * _linear(ripeness_value(a["ripeness"])) / max(_linear(base), 1e-3)  # linear
        val = t.math("MULTIPLY", sep.outputs[2], gain, clamp=True)
    t.link(hue, comb.inputs[0])
    t.link(sep.outputs[1], comb.inputs[1])
    t.link(val, comb.inputs[2])
    color = comb.outputs["Color"]
    base_color = color  # what indirect rays see with INDIRECT_COLOR "base": no procedural noise
    if a["ripeness"] is not None and INDIRECT_COLOR == "base":
        flat = t.node("ShaderNodeCombineColor")
        flat.mode = "HSV"
        flat.inputs[0].default_value = ripeness_hue(a["ripeness"]) + a["hue_shift"]
        t.link(sep.outputs[1], flat.inputs[1])
        t.link(val, flat.inputs[2])
        base_color = flat.outputs["Color"]
    rough = t.math("ADD", 0.0, a["roughness"])
    # blemishes: sparse spots where a mid-frequency noise exceeds a coverage-dependent threshold
    spot_thr = 0.70 - 0.25 * a["blemish"]
    spots = t.smooth(t.noise(p, 90.0, NOISE_DETAIL["spots"]), spot_thr, spot_thr + 0.03)
    color = t.mix(t.math("MULTIPLY", spots, 0.85 * min(1.0, 4 * a["blemish"])), color, BLEMISH_RGB)
    if a["wind_scar"] > 0:  # a streak: noise stretched along one model axis
        stretch = t.node("ShaderNodeMapping")
        stretch.inputs["Scale"].default_value = (1.0, 0.12, 1.0)
        t.link(p, stretch.inputs["Vector"])
        scar = t.smooth(t.noise(stretch.outputs["Vector"], 40.0, NOISE_DETAIL["scar"]), 0.62, 0.66, 0.0, a["wind_scar"])
        color = t.mix(scar, color, SCAR_RGB)
        rough = t.math("ADD", rough, t.math("MULTIPLY", scar, 0.3))
    if a["sooty_mould"] > 0:
        soot = t.smooth(t.noise(p, 18.0, NOISE_DETAIL["soot"]), 0.5, 0.7, 0.0, a["sooty_mould"])
        color = t.mix(soot, color, SOOTY_RGB)
        rough = t.math("ADD", rough, t.math("MULTIPLY", soot, 0.35))
    # Shader branches (Mix Shader with a 0/1 factor: Cycles skips the nodes only the other branch uses):
    # the calyx and stem are evaluated only in a cap around the +Z pole, the micro-relief bump only for
    # camera rays (see :data:`DETAIL_FOR_CAMERA_RAYS_ONLY`).
    xyz = t.node("ShaderNodeSeparateXYZ")
    t.link(coord, xyz.inputs[0])
    rho2 = t.math("ADD", t.math("MULTIPLY", xyz.outputs[0], xyz.outputs[0]),
                  t.math("MULTIPLY", xyz.outputs[1], xyz.outputs[1]))
    top = t.math("GREATER_THAN", xyz.outputs[2], 0.0)
    cap_r = a["calyx_mm"] * M_PER_MM + CAP_MARGIN_M  # calyx and stem are exactly 0 beyond calyx_mm
    in_cap = t.math("MULTIPLY", t.math("LESS_THAN", rho2, cap_r * cap_r), top)
    # calyx: five-pointed star around the +Z pole (object coordinates without the texture shift)
    rho = t.math("SQRT", rho2)
    phi = t.math("ARCTAN2", xyz.outputs[1], xyz.outputs[0])
    lobes = t.math("ABSOLUTE", t.math("COSINE", t.math("MULTIPLY", phi, 2.5)))
    star_r = t.math("MULTIPLY", t.math("ADD", t.math("MULTIPLY", lobes, 0.45), 0.55), a["calyx_mm"] * M_PER_MM)
    rel = t.math("DIVIDE", rho, star_r)
    calyx = t.math("MULTIPLY", t.smooth(rel, 0.85, 1.0, 1.0, 0.0), top)
    stem = t.math("MULTIPLY", t.smooth(rho, 0.30 * a["calyx_mm"] * M_PER_MM, 0.38 * a["calyx_mm"] * M_PER_MM,
                                       1.0, 0.0), top)
    cap_color = t.mix(stem, t.mix(calyx, color, CALYX_RGB), STEM_RGB)
    cap_rough = t.math("ADD", rough, t.math("MULTIPLY", calyx, 0.2), clamp=True)
    body_rough = t.math("ADD", rough, 0.0, clamp=True)  # the cap's value where calyx = 0, bit for bit
    # micro-relief: oil-gland cells (voronoi distance: pits at the cell centres) + fine noise
    vor = t.node("ShaderNodeTexVoronoi", Scale=1.0 / (a["gland_mm"] * M_PER_MM))
    t.link(p, vor.inputs["Vector"])
    strength = min(1.0, a["bump"] + 0.15)
    grad = 0.7 / (a["gland_mm"] * M_PER_MM)
    if FINE_RELIEF == "cells" and GLAND_NORMAL == "analytic":  # each gland's depth 0.6..1.4 x, from its cell hash
        height = None
        grad = t.math("MULTIPLY", t.math("ADD", t.math("MULTIPLY", vor.outputs["Color"], 0.8), 0.6), grad)
        normal = t.gland_normal(p, vor, grad, strength)
    else:
        fine = t.math("MULTIPLY", t.noise(p, 900.0, NOISE_DETAIL["fine"]), 0.3)
        if GLAND_NORMAL == "analytic":
            height, normal = fine, t.gland_normal(p, vor, grad, strength)
        else:
            height, normal = t.math("ADD", t.math("MULTIPLY", vor.outputs["Distance"], 0.7), fine), None
    body = t.bsdf(color, body_rough, normal if height is None else t.bump(height, strength, normal))
    cap_h = t.math("MULTIPLY", calyx, 0.4) if height is None else t.math("ADD", height, t.math("MULTIPLY", calyx, 0.4))
    cap = t.bsdf(cap_color, cap_rough, t.bump(cap_h, strength, normal))
    shader = t.mix_shader(in_cap, body, cap)
    if DETAIL_FOR_CAMERA_RAYS_ONLY:
        path = t.node("ShaderNodeLightPath")
        base_rough = body_rough if INDIRECT_COLOR == "full" else t.math("ADD", 0.0, a["roughness"], clamp=True)
        shader = t.mix_shader(path.outputs["Is Camera Ray"], t.bsdf(base_color, base_rough), shader)
    t.link(shader, out.inputs["Surface"])
