"""Cycles materials for the orchard's generated occluders: bark, two-sided leaves, ground.

Every function takes the ``bpy`` module and returns a new material; base colours come from the meshes'
vertex colours (attribute ``Col``, see :mod:`hwangmod.scene.tree` and :mod:`hwangmod.scene.ground`). Texture
scales are per metre (Blender units). Only hwangmod/render/ imports bpy.
"""

from __future__ import annotations

from hwangmod.render.materials import nodes

LEAF_TRANSLUCENCY = 0.3  # share of the leaf's light that is diffuse transmission
LEAF_BACK_LIGHTEN = 1.6  # the underside is paler than the vertex colour (the front)


def _vcol(nt):
    attr = nt.nodes.new("ShaderNodeVertexColor")
    attr.layer_name = "Col"
    return attr


def _noisy_colour(nt, scale: float, detail: float, blend: str, factor: float):
    """The vertex colour blended (``blend``: MULTIPLY, OVERLAY, ...) with a grey noise of ``scale`` per metre:
    -> (noise node, mix node whose Result is the colour)."""
    col = _vcol(nt)
    noise = nt.nodes.new("ShaderNodeTexNoise")
    noise.inputs["Scale"].default_value = scale
    noise.inputs["Detail"].default_value = detail
    mix = nt.nodes.new("ShaderNodeMix")
    mix.data_type = "RGBA"
    mix.blend_type = blend
    mix.inputs["Factor"].default_value = factor
    nt.links.new(col.outputs["Color"], mix.inputs["A"])
    nt.links.new(noise.outputs["Fac"], mix.inputs["B"])
    return noise, mix


def bark(bpy, name="bark"):
    """Bark: vertex colour darkened by fine noise, diffuse (matte), with a noise bump."""
    mat, nt, out = nodes(bpy, name)
    noise, mix = _noisy_colour(nt, 180.0, 2.0, "MULTIPLY", 0.5)
    bsdf = nt.nodes.new("ShaderNodeBsdfDiffuse")  # matte; much cheaper than a principled BSDF
    bump = nt.nodes.new("ShaderNodeBump")
    bump.inputs["Strength"].default_value = 0.4
    bump.inputs["Distance"].default_value = 0.001
    nt.links.new(mix.outputs["Result"], bsdf.inputs["Color"])
    nt.links.new(noise.outputs["Fac"], bump.inputs["Height"])
    nt.links.new(bump.outputs["Normal"], bsdf.inputs["Normal"])
    nt.links.new(bsdf.outputs["BSDF"], out.inputs["Surface"])
    return mat


def leaf(bpy, name="citrus_leaf"):
    """Two-sided citrus leaf: a dark glossy front (principled, low roughness, the vertex colour), a paler
    matte back (diffuse; Geometry > Backfacing picks it), both mixed with diffuse translucency (sunlit leaves
    glow from behind)."""
    mat, nt, out = nodes(bpy, name)
    col = _vcol(nt)
    geo = nt.nodes.new("ShaderNodeNewGeometry")
    front = nt.nodes.new("ShaderNodeBsdfPrincipled")
    front.inputs["Roughness"].default_value = 0.28
    back = nt.nodes.new("ShaderNodeBsdfDiffuse")  # the matte underside: diffuse is enough, and cheaper
    pale = nt.nodes.new("ShaderNodeHueSaturation")
    pale.inputs["Value"].default_value = LEAF_BACK_LIGHTEN
    pale.inputs["Saturation"].default_value = 0.8
    pale.inputs["Hue"].default_value = 0.49
    sides = nt.nodes.new("ShaderNodeMixShader")
    tr = nt.nodes.new("ShaderNodeBsdfTranslucent")
    glow = nt.nodes.new("ShaderNodeHueSaturation")
    glow.inputs["Value"].default_value = 1.8
    glow.inputs["Saturation"].default_value = 1.2
    glow.inputs["Hue"].default_value = 0.52
    mix = nt.nodes.new("ShaderNodeMixShader")
    mix.inputs["Fac"].default_value = LEAF_TRANSLUCENCY
    nt.links.new(col.outputs["Color"], front.inputs["Base Color"])
    nt.links.new(col.outputs["Color"], pale.inputs["Color"])
    nt.links.new(pale.outputs["Color"], back.inputs["Color"])
    nt.links.new(col.outputs["Color"], glow.inputs["Color"])
    nt.links.new(glow.outputs["Color"], tr.inputs["Color"])
    nt.links.new(geo.outputs["Backfacing"], sides.inputs["Fac"])
    nt.links.new(front.outputs["BSDF"], sides.inputs[1])
    nt.links.new(back.outputs["BSDF"], sides.inputs[2])
    nt.links.new(sides.outputs["Shader"], mix.inputs[1])
    nt.links.new(tr.outputs["BSDF"], mix.inputs[2])
    nt.links.new(mix.outputs["Shader"], out.inputs["Surface"])
    return mat


def ground(bpy, name="ground"):
    """Ground: vertex colours (soil, grass, litter patches) broken up by one cheap noise, diffuse, no bump.
    (The ground fills much of an orchard image: a principled BSDF with a detailed noise bump doubled the
    render time per image, see docs/benchmarks.md.)"""
    mat, nt, out = nodes(bpy, name)
    _, mix = _noisy_colour(nt, 25.0, 1.0, "OVERLAY", 0.6)  # grey modulation: keeps the vertex colours' hue
    bsdf = nt.nodes.new("ShaderNodeBsdfDiffuse")
    nt.links.new(mix.outputs["Result"], bsdf.inputs["Color"])
    nt.links.new(bsdf.outputs["BSDF"], out.inputs["Surface"])
    return mat


def for_kind(bpy, kind: str, cache: dict):
    """The material of an occluder kind (one per kind per scene, kept in ``cache``), None for mesh files."""
    make = {"tree_wood": bark, "neighbour_wood": bark, "tree_leaves": leaf, "neighbour_leaves": leaf,
            "ground": ground}.get(kind)
    if make is None:
        return None
    key = make.__name__
    if key not in cache:
        cache[key] = make(bpy)
    return cache[key]
