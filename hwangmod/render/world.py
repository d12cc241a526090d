"""Cycles world and lights of a SceneSpec: sky background, sun lamp, point lights (spec mm -> Blender m).

The sun lamp's direction follows ``lights.sun`` (elevation above the horizon, azimuth from world +X
towards +Y). ``lights.sky`` (absent = today's uniform sky) picks the world: Blender's multiple-scattering
sky texture with its sun disc off and its sun at the lamp's direction (the lamp is the only sun), a CIE
overcast sky (radiance (1 + 2 sin h) / 3 of the zenith's at elevation h), or an equirectangular
environment map rotated about world Z; ``exposure_ev`` scales the rendered (linear) image by 2**ev through
Cycles' film exposure. Only hwangmod/render/ imports bpy.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

SKY_RGB = (0.45, 0.62, 0.9)  # the uniform sky colour (linear RGB)
OVERCAST_RGB = (0.70, 0.72, 0.75)  # the overcast sky colour at the zenith (linear RGB)
OVERCAST_NORM = 9.0 / 7.0  # zenith radiance of a CIE overcast sky with the horizontal irradiance of a uniform one
# Blender's sky texture (sun disc off, sun at 45 deg) gives a white horizontal plane 7.3x the radiance that
# SKY_RGB at strength 1 gives (x2.5 at 5 deg, x8.5 at 80 deg; 64 spp, bench/sky_pictures.py --calibrate):
# this scale makes sky_strength mean the same irradiance for both skies with the sun at 45 deg.
PHYSICAL_SKY_SCALE = 0.137
SUN_ANGLE_DEG = 0.53  # the sun's angular diameter on a clear day
# World importance-map resolution per sky model. Cycles' automatic choice rebuilds a large map (and the sky
# texture's table) at every render: +2.0 s per image with 1 thread for the physical sky, whatever the image
# size (bench/sky_pictures.py); these smooth skies need little (no sun disc), a map's sun a finer one.
MAP_RESOLUTION = {"physical": 256, "overcast": 128, "hdri": 512}


def sky_of(lights) -> dict:
    """``lights.sky`` or today's default (uniform sky, no exposure change)."""
    return lights.get("sky") or {"model": "uniform", "exposure_ev": 0.0}


def world(bpy, lights, bg):
    """The world background of ``lights.sky`` (uniform sky colour at ``lights.sky_strength`` by default)
    and the film exposure."""
    w = bpy.data.worlds.new("world")
    bpy.context.scene.world = w
    w.use_nodes = True
    nt = w.node_tree
    back = nt.nodes.get("Background") or nt.nodes.new("ShaderNodeBackground")
    back.inputs["Strength"].default_value = lights["sky_strength"]
    out = nt.nodes.get("World Output") or nt.nodes.new("ShaderNodeOutputWorld")
    nt.links.new(back.outputs["Background"], out.inputs["Surface"])
    sky = sky_of(lights)
    model = sky["model"]
    if model == "uniform":
        back.inputs["Color"].default_value = (*SKY_RGB, 1.0)
    elif model == "physical":
        tex = nt.nodes.new("ShaderNodeTexSky")
        set_sky_sun(tex, lights["sun"])
        tex.aerosol_density = sky.get("aerosol_density", 1.0)
        nt.links.new(tex.outputs["Color"], back.inputs["Color"])
        back.inputs["Strength"].default_value = lights["sky_strength"] * PHYSICAL_SKY_SCALE
    elif model == "overcast":
        back.inputs["Color"].default_value = (*OVERCAST_RGB, 1.0)
        coord, sep = nt.nodes.new("ShaderNodeTexCoord"), nt.nodes.new("ShaderNodeSeparateXYZ")
        up, grad = nt.nodes.new("ShaderNodeMath"), nt.nodes.new("ShaderNodeMath")
        up.operation, grad.operation = "MAXIMUM", "MULTIPLY_ADD"
        up.inputs[1].default_value = 0.0
        k = lights["sky_strength"] * OVERCAST_NORM
        grad.inputs[1].default_value, grad.inputs[2].default_value = 2.0 * k / 3.0, k / 3.0
        nt.links.new(coord.outputs["Generated"], sep.inputs[0])
        nt.links.new(sep.outputs["Z"], up.inputs[0])
        nt.links.new(up.outputs[0], grad.inputs[0])
        nt.links.new(grad.outputs[0], back.inputs["Strength"])
    elif model == "hdri":
        coord, mapping = nt.nodes.new("ShaderNodeTexCoord"), nt.nodes.new("ShaderNodeMapping")
        env = nt.nodes.new("ShaderNodeTexEnvironment")
        env.image = load_hdri(bpy, sky["hdri"])
        mapping.inputs["Rotation"].default_value = (0.0, 0.0, np.radians(sky["rotation_deg"]))
        nt.links.new(coord.outputs["Generated"], mapping.inputs["Vector"])
        nt.links.new(mapping.outputs["Vector"], env.inputs["Vector"])
        nt.links.new(env.outputs["Color"], back.inputs["Color"])
    else:
        raise ValueError(f"unknown sky model {model!r}")
    if model in MAP_RESOLUTION:
        w.cycles.sampling_method = "MANUAL"
        w.cycles.sample_map_resolution = MAP_RESOLUTION[model]
    if "sky" in lights:
        bpy.context.scene.cycles.film_exposure = float(2.0 ** sky["exposure_ev"])


def set_sky_sun(tex, sun) -> None:
    """Blender's sky texture with its sun disc off and its sun where the lamp points: Cycles puts the sky's
    sun at azimuth 90 deg - ``sun_rotation`` from +X (checked by rendering a sphere lit by the disc)."""
    tex.sky_type = "MULTIPLE_SCATTERING"
    tex.sun_disc = False
    tex.sun_elevation = float(np.radians(sun["elevation_deg"]))
    tex.sun_rotation = float(np.radians((90.0 - sun["azimuth_deg"]) % 360.0))


def sky_sun_direction(tex) -> np.ndarray:
    """Unit vector towards the sun of a sky texture node (inverse of :func:`set_sky_sun`)."""
    return sun_direction(np.degrees(tex.sun_elevation), 90.0 - np.degrees(tex.sun_rotation))


_DECODED: set[str] = set()  # maps fully decoded once in this process


def decode_check(path) -> None:
    """Decode the whole map once (OpenEXR / OpenCV) before Blender sees it: Blender 5.0.1 crashes
    (SIGSEGV) on a truncated EXR whose header reads; FormatError naming the file instead."""
    from hwangmod.core.errors import FormatError

    path = str(path)
    if path in _DECODED:
        return
    ok = False
    with _Quiet():  # the decoders' C code prints its own complaints: the FormatError is the message
        try:
            if path.lower().endswith(".exr"):
                import OpenEXR

                with OpenEXR.File(path) as f:
                    ok = len(f.channels()) > 0
            else:
                import cv2

                ok = cv2.imread(path, cv2.IMREAD_UNCHANGED) is not None
        except Exception:
            ok = False
    if not ok:
        raise FormatError("environment map cannot be decoded (truncated or corrupt)", Path(path))
    _DECODED.add(path)


class _Quiet:
    """Silence the C-level stdout and stderr (file descriptors 1 and 2) for a while."""

    def __enter__(self):
        import os
        import sys

        sys.stdout.flush()
        sys.stderr.flush()
        self.saved = [os.dup(1), os.dup(2)]
        null = os.open(os.devnull, os.O_WRONLY)
        os.dup2(null, 1)
        os.dup2(null, 2)
        os.close(null)

    def __exit__(self, *exc):
        import os

        for fd, saved in zip((1, 2), self.saved):
            os.dup2(saved, fd)
            os.close(saved)


def load_hdri(bpy, path):
    """The environment map as a Blender image; HwangmodError naming the file when it cannot be decoded."""
    from hwangmod.core.errors import FormatError

    decode_check(path)
    try:
        img = bpy.data.images.load(str(path), check_existing=True)
        ok = img.size[0] > 0 and img.size[1] > 0
    except RuntimeError as exc:
        raise FormatError(f"Blender cannot load the environment map ({str(exc).strip()})", Path(path)) from None
    if not ok:
        raise FormatError("Blender cannot load the environment map (no pixels)", Path(path))
    return img


def sun_direction(elevation_deg: float, azimuth_deg: float) -> np.ndarray:
    """Unit vector from the scene towards the sun (world frame, Z up)."""
    el, az = np.radians(elevation_deg), np.radians(azimuth_deg)
    return np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])


def lamps(bpy, lights, matrix):
    """The sun lamp (none under an environment map, which carries its own sun) and the point lights;
    ``matrix(R, t_mm)`` makes a Blender matrix_world."""
    sc = bpy.context.scene
    sun = lights["sun"]
    sky = sky_of(lights)
    if sky["model"] != "hdri":
        ld = bpy.data.lights.new("sun", type="SUN")
        ld.energy = sun["strength"]
        ld.color = sun["color"]
        ld.angle = np.radians(sky.get("sun_angle_deg", SUN_ANGLE_DEG))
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
