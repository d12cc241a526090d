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


def background(bpy, bg):
    """The emissive background dome: a background image, or a palette-modulated voronoi/noise texture."""
    mat, nt, out = nodes(bpy, "background")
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
        noise = nt.nodes.new("ShaderNodeTexVoronoi") if bg["kind"] == "foliage" else nt.nodes.new("ShaderNodeTexNoise")
        noise.inputs["Scale"].default_value = bg["noise_scale"]
        ramp = nt.nodes.new("ShaderNodeValToRGB")
        ramp.color_ramp.elements[0].color = (*ca, 1.0)
        ramp.color_ramp.elements[1].color = (*cb, 1.0)
        out_name = "Distance" if bg["kind"] == "foliage" else "Fac"
        nt.links.new(noise.outputs[out_name], ramp.inputs["Fac"])
        nt.links.new(ramp.outputs["Color"], emit.inputs["Color"])
    nt.links.new(emit.outputs["Emission"], out.inputs["Surface"])
    return mat
