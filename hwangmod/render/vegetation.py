"""Cycles materials for the orchard's generated occluders (bark, two-sided leaves, ground) and instanced leaves.

Every material function takes the ``bpy`` module and returns a new material; base colours come from the
meshes' vertex colours (attribute ``Col``, see :mod:`hwangmod.scene.tree` and :mod:`hwangmod.scene.ground`),
or for instanced leaves from the instancer's per-leaf ``Col``. Texture scales are per metre (Blender units).

Instanced leaves (a tree generator with ``leaf_instances``, :func:`hwangmod.scene.tree.leaf_instances`): one
object whose geometry nodes put one of the prototype leaf meshes on each leaf's point (rotation, uniform
scale, prototype index and colour as point attributes), so Cycles keeps one copy of each blade and a BVH of
instances. The prototypes live in a collection that is not linked to the scene (not rendered themselves)
and carry the occluder's ``pass_index``: Cycles' object index of an instance is its prototype's.
Only hwangmod/render/ imports bpy.
"""

from __future__ import annotations

import numpy as np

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


def _instancer_col(nt):
    attr = nt.nodes.new("ShaderNodeAttribute")
    attr.attribute_type = "INSTANCER"
    attr.attribute_name = "Col"
    return attr


def leaf(bpy, name="citrus_leaf", instanced: bool = False):
    """Two-sided citrus leaf: a dark glossy front (principled, low roughness, the vertex colour — or, for
    instanced leaves, the instancer's per-leaf colour), a paler matte back (diffuse; Geometry > Backfacing
    picks it), both mixed with diffuse translucency (sunlit leaves glow from behind)."""
    mat, nt, out = nodes(bpy, name)
    col = _instancer_col(nt) if instanced else _vcol(nt)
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


def for_kind(bpy, kind: str, cache: dict, instanced: bool = False):
    """The material of an occluder kind (one per kind per scene, kept in ``cache``), None for mesh files."""
    make = {"tree_wood": bark, "neighbour_wood": bark, "tree_leaves": leaf, "neighbour_leaves": leaf,
            "ground": ground}.get(kind)
    if make is None:
        return None
    key = make.__name__ + ("_instanced" if instanced else "")
    if key not in cache:
        cache[key] = make(bpy, key, instanced=True) if instanced else make(bpy)
    return cache[key]


def instanced(o: dict) -> bool:
    """Is occluder ``o`` a tree's leaves to be built as instances (its generator has ``leaf_instances``)?"""
    g = o.get("generator") or {}
    return o["kind"].endswith("_leaves") and g.get("kind") == "citrus_tree" and bool(g.get("leaf_instances"))


def _quaternions(Rm: np.ndarray) -> np.ndarray:
    """(L, 4) unit quaternions (w, x, y, z) of proper rotation matrices (L, 3, 3) (Shepperd's method)."""
    m = Rm
    tr = m[:, 0, 0] + m[:, 1, 1] + m[:, 2, 2]
    cand = np.stack([tr, m[:, 0, 0], m[:, 1, 1], m[:, 2, 2]], 1)
    k = np.argmax(cand, 1)
    q = np.zeros((len(m), 4))
    for i in range(4):
        s = k == i
        if not s.any():
            continue
        a = m[s]
        if i == 0:
            r = np.sqrt(1 + tr[s]) * 2
            q[s] = np.c_[r / 4, (a[:, 2, 1] - a[:, 1, 2]) / r, (a[:, 0, 2] - a[:, 2, 0]) / r, (a[:, 1, 0] - a[:, 0, 1]) / r]
        else:
            j, m2 = i % 3, (i + 1) % 3  # the two axes after c = i - 1 (x=0, y=1, z=2), cyclically
            c = i - 1
            r = np.sqrt(1 + 2 * a[:, c, c] - tr[s]) * 2
            qq = np.zeros((s.sum(), 4))
            qq[:, 0] = (a[:, m2, j] - a[:, j, m2]) / r
            qq[:, 1 + c] = r / 4
            qq[:, 1 + j] = (a[:, j, c] + a[:, c, j]) / r
            qq[:, 1 + m2] = (a[:, m2, c] + a[:, c, m2]) / r
            q[s] = qq
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def leaf_instancer(bpy, name: str, leaves, colors, pass_index: int, material, matrix, make_mesh, m_per_mm: float):
    """The object that instances a tree's leaves (``leaves`` a :class:`hwangmod.scene.tree.LeafInstances`,
    mm, tree-local; ``colors`` (L, 3) uint8) at ``matrix`` (the occluder's pose, metres); ``make_mesh(key,
    MeshData)`` builds a Blender mesh in metres."""
    from hwangmod.bop.ply import MeshData
    from hwangmod.scene.tree import leaf_faces

    coll = bpy.data.collections.new(f"{name}_protos")  # not linked to the scene: only its instances render
    for k, pv in enumerate(leaves.protos):
        ob = bpy.data.objects.new(f"{name}_proto{k}", make_mesh(f"{name}_proto{k}", MeshData(pv, leaf_faces(), None)))
        ob.pass_index = int(pass_index)
        ob.active_material = material
        coll.objects.link(ob)
    n = len(leaves.which)
    scale = np.linalg.norm(leaves.frame[:, :, 0], axis=1)
    pm = bpy.data.meshes.new(f"{name}_points")
    pm.vertices.add(n)
    pm.vertices.foreach_set("co", (leaves.base * m_per_mm).ravel().astype(np.float32))
    attrs = (("rot", "QUATERNION", "value", _quaternions(leaves.frame / scale[:, None, None])),
             ("scl", "FLOAT", "value", scale), ("proto", "INT", "value", leaves.which.astype(np.int32)),
             ("Col", "FLOAT_COLOR", None, np.c_[np.asarray(colors, float) / 255.0, np.ones(n)]))
    for key, typ, field, val in attrs:
        a = pm.attributes.new(key, typ, "POINT")
        if field is None:
            field = "color_srgb" if n and hasattr(a.data[0], "color_srgb") else "color"
        a.data.foreach_set(field, np.asarray(val).ravel().astype(np.int32 if typ == "INT" else np.float32))
    ob = bpy.data.objects.new(name, pm)
    bpy.context.scene.collection.objects.link(ob)
    ob.matrix_world = matrix
    ob.pass_index = int(pass_index)
    ob.modifiers.new("leaf_instances", "NODES").node_group = _instancer_nodes(bpy, coll)
    return ob


def _instancer_nodes(bpy, coll):
    """Geometry nodes: Instance on Points, picking child ``proto`` of ``coll``, rotation ``rot``, scale ``scl``
    (the points' ``Col`` passes on to the instances for the material's instancer attribute)."""
    ng = bpy.data.node_groups.new(f"{coll.name}_nodes", "GeometryNodeTree")
    ng.interface.new_socket("Geometry", in_out="INPUT", socket_type="NodeSocketGeometry")
    ng.interface.new_socket("Geometry", in_out="OUTPUT", socket_type="NodeSocketGeometry")
    n, link = ng.nodes, ng.links.new
    gin, gout = n.new("NodeGroupInput"), n.new("NodeGroupOutput")
    info = n.new("GeometryNodeCollectionInfo")
    info.inputs["Collection"].default_value = coll
    info.inputs["Separate Children"].default_value = True
    info.inputs["Reset Children"].default_value = True
    put = n.new("GeometryNodeInstanceOnPoints")
    put.inputs["Pick Instance"].default_value = True

    def named(key, data_type):
        r = n.new("GeometryNodeInputNamedAttribute")
        r.data_type = data_type
        r.inputs["Name"].default_value = key
        return r.outputs["Attribute"]

    link(gin.outputs[0], put.inputs["Points"])
    link(info.outputs[0], put.inputs["Instance"])
    link(named("proto", "INT"), put.inputs["Instance Index"])
    link(named("rot", "QUATERNION"), put.inputs["Rotation"])
    link(named("scl", "FLOAT"), put.inputs["Scale"])
    link(put.outputs[0], gout.inputs[0])
    return ng
