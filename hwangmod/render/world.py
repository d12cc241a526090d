"""Cycles world and lights of a SceneSpec: sky background, sun lamp, point lights (spec mm -> Blender m).

The sun lamp's direction follows ``lights.sun`` (elevation above the horizon, azimuth from world +X
towards +Y). Only hwangmod/render/ imports bpy.
"""

from __future__ import annotations

import numpy as np

SKY_RGB = (0.45, 0.62, 0.9)  # the uniform sky colour (linear RGB)


def world(bpy, lights, bg):
    """The world background: a uniform sky colour at ``lights.sky_strength``."""
    w = bpy.data.worlds.new("world")
    bpy.context.scene.world = w
    w.use_nodes = True
    nt = w.node_tree
    back = nt.nodes.get("Background") or nt.nodes.new("ShaderNodeBackground")
    back.inputs["Color"].default_value = (*SKY_RGB, 1.0)
    back.inputs["Strength"].default_value = lights["sky_strength"]
    out = nt.nodes.get("World Output") or nt.nodes.new("ShaderNodeOutputWorld")
    nt.links.new(back.outputs["Background"], out.inputs["Surface"])


def sun_direction(elevation_deg: float, azimuth_deg: float) -> np.ndarray:
    """Unit vector from the scene towards the sun (world frame, Z up)."""
    el, az = np.radians(elevation_deg), np.radians(azimuth_deg)
    return np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])


def lamps(bpy, lights, matrix):
    """The sun lamp and the point lights; ``matrix(R, t_mm)`` makes a Blender matrix_world."""
    sc = bpy.context.scene
    sun = lights["sun"]
    ld = bpy.data.lights.new("sun", type="SUN")
    ld.energy = sun["strength"]
    ld.color = sun["color"]
    ld.angle = np.radians(0.53)
    ob = bpy.data.objects.new("sun", ld)
    sc.collection.objects.link(ob)
    z = sun_direction(sun["elevation_deg"], sun["azimuth_deg"])  # the lamp's +Z points at the sun
    x = np.cross([0, 0, 1.0], z) if abs(z[2]) < 0.999 else np.array([1.0, 0, 0])
    x /= np.linalg.norm(x)
    ob.matrix_world = matrix(np.stack([x, np.cross(z, x), z], 1), [0, 0, 0])
    for k, p in enumerate(lights["points"]):
        lp = bpy.data.lights.new(f"point_{k}", type="POINT")
        lp.energy = p["strength_w"]
        lp.color = p["color"]
        lp.shadow_soft_size = 0.05
        obp = bpy.data.objects.new(f"point_{k}", lp)
        sc.collection.objects.link(obp)
        obp.matrix_world = matrix(np.eye(3), p["t"])
