"""Cycles materials (node trees) for the objects of a SceneSpec: fruit peel, leaves, bark, background dome.

Every function takes the ``bpy`` module and returns a new material; colours come from the meshes' vertex
colours (attribute ``Col``) modulated by the spec's per-instance appearance. Only hwangmod/render/ imports bpy.
"""

from __future__ import annotations

import numpy as np


def nodes(bpy, name):
    """A new node material with no nodes but its output: (material, node tree, output node)."""
    mat = bpy.data.materials.new(name)
    mat.use_nodes = True
    nt = mat.node_tree
    for n in list(nt.nodes):
        nt.nodes.remove(n)
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    return mat, nt, out


def peel(bpy, name, app):
    """Fruit peel (:mod:`hwangmod.render.peel`): hue from the instance's ripeness index over the model's
    vertex-colour mottling, oil-gland bump, blemishes, calyx and stem; shading only."""
    from hwangmod.render import peel as peel_tree

    mat, nt, out = nodes(bpy, name)
    peel_tree.build(nt, out, app)
    return mat


def leaf(bpy, name):
    """Leaf: vertex colour, principled BSDF mixed with 25 % translucency."""
    mat, nt, out = nodes(bpy, name)
    attr = nt.nodes.new("ShaderNodeVertexColor")
    attr.layer_name = "Col"
    bsdf = nt.nodes.new("ShaderNodeBsdfPrincipled")
    bsdf.inputs["Roughness"].default_value = 0.45
    tr = nt.nodes.new("ShaderNodeBsdfTranslucent")
    mix = nt.nodes.new("ShaderNodeMixShader")
    mix.inputs["Fac"].default_value = 0.25
    nt.links.new(attr.outputs["Color"], bsdf.inputs["Base Color"])
    nt.links.new(attr.outputs["Color"], tr.inputs["Color"])
    nt.links.new(bsdf.outputs["BSDF"], mix.inputs[1])
    nt.links.new(tr.outputs["BSDF"], mix.inputs[2])
    nt.links.new(mix.outputs["Shader"], out.inputs["Surface"])
    return mat


def plain(bpy, name, roughness=0.7):
    """Vertex colour into a principled BSDF (bark of the mesh branches)."""
    mat, nt, out = nodes(bpy, name)
    attr = nt.nodes.new("ShaderNodeVertexColor")
    attr.layer_name = "Col"
    bsdf = nt.nodes.new("ShaderNodeBsdfPrincipled")
    bsdf.inputs["Roughness"].default_value = roughness
    nt.links.new(attr.outputs["Color"], bsdf.inputs["Base Color"])
    nt.links.new(bsdf.outputs["BSDF"], out.inputs["Surface"])
    return mat


BACKGROUND_PALETTES = {"foliage": ([0.05, 0.16, 0.03], [0.22, 0.3, 0.08]), "soil": ([0.16, 0.1, 0.05], [0.35, 0.27, 0.17])}
# The foliage dome's cell pattern is baked once per scene into an equirectangular image of this many texels
# (0.35 deg each: 3-4 pixels of the 640x480 job's camera; a cell spans 10-50 deg) instead of a voronoi
# texture per shading point (issue 31: ~27 % of the job's render instructions when the dome is foliage).
BAKE_SIZE = (1024, 512)
BAKE_DOME = True


def _hash01(c: np.ndarray, k: int) -> np.ndarray:
    """A uniform float in [0, 1) per integer cell ``c`` (..., 3) and channel ``k`` (integer hash, uint32)."""
    h = (c[..., 0].astype(np.uint32) * np.uint32(0x8DA6B343) ^ c[..., 1].astype(np.uint32) * np.uint32(0xD8163841)
         ^ c[..., 2].astype(np.uint32) * np.uint32(0xCB1AB31F) ^ np.uint32(0x9E3779B9 * (k + 1) & 0xFFFFFFFF))
    for m in (0x7FEB352D, 0x846CA68B):  # lowbias32 finaliser
        h ^= h >> np.uint32(16)
        h *= np.uint32(m)
    h ^= h >> np.uint32(16)
    return (h >> np.uint32(8)).astype(np.float32) * np.float32(1.0 / (1 << 24))


def voronoi_f1(x: np.ndarray) -> np.ndarray:
    """Distance from each point ``x`` (..., 3) to the nearest feature point of a jittered unit grid (one
    uniform random point per cell, randomness 1, Euclidean): Cycles' Voronoi F1 with its own hash, so the
    same statistics, not the same cells."""
    cell = np.floor(x)
    local = (x - cell).astype(np.float32)  # float32 as Cycles: half the bake's time
    cell = cell.astype(np.int64)
    best = np.full(x.shape[:-1], np.inf, np.float32)
    for off in np.array(np.meshgrid([-1, 0, 1], [-1, 0, 1], [-1, 0, 1], indexing="ij")).reshape(3, -1).T:
        c = cell + off
        d2 = sum((off[k] + _hash01(c, k) - local[..., k]) ** 2 for k in range(3))
        np.minimum(best, d2, out=best)
    return np.sqrt(best)


def dome_bake(scale: float, size=BAKE_SIZE) -> np.ndarray:
    """(height, width) voronoi F1 distance of the dome's generated coordinates (0.5 + d / 2, d the unit
    direction from the dome centre, as an unlinked texture node on a sphere centred in its box) x ``scale``
    on an equirectangular grid: column u = atan2(y, x) / 2pi + 0.5, row v = atan2(z, hypot(x, y)) / pi + 0.5
    (row 0 at the bottom, as Blender stores image pixels), texel centres."""
    w, h = size
    lon = ((np.arange(w) + 0.5) / w - 0.5) * 2 * np.pi
    lat = ((np.arange(h) + 0.5) / h - 0.5) * np.pi
    lon, lat = np.meshgrid(lon, lat)
    d = np.stack([np.cos(lat) * np.cos(lon), np.cos(lat) * np.sin(lon), np.sin(lat)], -1)
    return voronoi_f1((0.5 + 0.5 * d) * scale)


def _equirect_uv(nt):
    """Vector socket (u, v, 0) of the shading point's direction from the object origin (see :func:`dome_bake`)."""
    coord = nt.nodes.new("ShaderNodeTexCoord")
    xyz = nt.nodes.new("ShaderNodeSeparateXYZ")
    nt.links.new(coord.outputs["Object"], xyz.inputs[0])

    def math(op, a, b=None, c=None):
        n = nt.nodes.new("ShaderNodeMath")
        n.operation = op
        for i, x in enumerate((a, b, c)):
            if x is None:
                continue
            if isinstance(x, float):
                n.inputs[i].default_value = x
            else:
                nt.links.new(x, n.inputs[i])
        return n.outputs[0]

    x, y, z = xyz.outputs
    u = math("MULTIPLY_ADD", math("ARCTAN2", y, x), 1.0 / (2 * np.pi), 0.5)
    rho = math("SQRT", math("MULTIPLY_ADD", x, x, math("MULTIPLY", y, y)))
    v = math("MULTIPLY_ADD", math("ARCTAN2", z, rho), 1.0 / np.pi, 0.5)
    comb = nt.nodes.new("ShaderNodeCombineXYZ")
    nt.links.new(u, comb.inputs[0])
    nt.links.new(v, comb.inputs[1])
    return comb.outputs["Vector"]


def background(bpy, bg):
    """The emissive background dome: a background image, or a palette-modulated voronoi/noise texture. The
    dome is reached by bounce rays only (no light sampling of its ~1,300 emissive triangles: a dim emitter
    all round, where BSDF sampling is the better strategy and the light tree cost ~13 % of the render); the
    foliage voronoi is baked into an equirectangular image (:func:`dome_bake`, :data:`BAKE_SIZE`)."""
    mat, nt, out = nodes(bpy, "background")
    if BAKE_DOME:
        mat.cycles.emission_sampling = "NONE"
    a, b = BACKGROUND_PALETTES.get(bg["kind"], BACKGROUND_PALETTES["foliage"])
    ca = np.clip(np.asarray(a) * (0.6 + 0.8 * np.asarray(bg["color_a"])), 0, 1)
    cb = np.clip(np.asarray(b) * (0.6 + 0.8 * np.asarray(bg["color_b"])), 0, 1)
    emit = nt.nodes.new("ShaderNodeEmission")
    emit.inputs["Strength"].default_value = 1.0
    if bg.get("image"):
        tex = nt.nodes.new("ShaderNodeTexImage")
        tex.image = bpy.data.images.load(bg["image"])
        nt.links.new(tex.outputs["Color"], emit.inputs["Color"])
    else:
        ramp = nt.nodes.new("ShaderNodeValToRGB")
        ramp.color_ramp.elements[0].color = (*ca, 1.0)
        ramp.color_ramp.elements[1].color = (*cb, 1.0)
        if bg["kind"] == "foliage" and BAKE_DOME:
            dist = dome_bake(bg["noise_scale"]).astype(np.float32)
            img = bpy.data.images.new("dome_bake", BAKE_SIZE[0], BAKE_SIZE[1], float_buffer=True)
            rgba = np.ones((*dist.shape, 4), np.float32)
            rgba[..., :3] = dist[..., None]
            img.pixels.foreach_set(rgba.ravel())
            tex = nt.nodes.new("ShaderNodeTexImage")
            tex.image, tex.interpolation, tex.extension = img, "Linear", "REPEAT"
            nt.links.new(_equirect_uv(nt), tex.inputs["Vector"])
            nt.links.new(tex.outputs["Color"], ramp.inputs["Fac"])
        else:
            noise = nt.nodes.new("ShaderNodeTexVoronoi") if bg["kind"] == "foliage" else nt.nodes.new("ShaderNodeTexNoise")
            noise.inputs["Scale"].default_value = bg["noise_scale"]
            nt.links.new(noise.outputs["Distance" if bg["kind"] == "foliage" else "Fac"], ramp.inputs["Fac"])
        nt.links.new(ramp.outputs["Color"], emit.inputs["Color"])
    nt.links.new(emit.outputs["Emission"], out.inputs["Surface"])
    return mat
