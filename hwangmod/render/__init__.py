"""Rendering a SceneSpec: Cycles through bpy (the only package that imports bpy) or the bpy-free rasteriser.

Owns: :func:`create_engine` (the job's :class:`hwangmod.scene.spec.Engine`, imported lazily: bpy loads
only for a Cycles job), ``blender`` (build a Blender scene from a spec, render each view's rgb/depth/index passes), ``exr``
(decode Cycles' multilayer EXR, no bpy), ``quality`` (PSNR/SSIM of a render against a reference, no bpy)
and ``raster_engine`` (the same passes from hwangmod.core.raster).
May import: numpy, scikit-image (quality, lazily), bpy/mathutils (blender only), OpenEXR, hwangmod.core.geometry,
hwangmod.core.raster, hwangmod.core.errors, hwangmod.bop (mesh data) and the spec's home in scene/ — ``scene.spec``,
``scene.index_pass``, ``scene.render_settings`` — never the sampler.
"""

from __future__ import annotations

ENGINES = ("cycles", "raster")  # [render] engine: Cycles through bpy (the default), or the bpy-free rasteriser


def create_engine(render_cfg: dict):
    """The :class:`hwangmod.scene.spec.Engine` that ``render_cfg["engine"]`` names (a job's ``[render]``;
    default "cycles"), built from ``render_cfg``. Its module is imported here, on demand, so asking for
    the raster engine never imports bpy. An unknown name is a ValueError (the job schema checks it first)."""
    name = render_cfg.get("engine", "cycles")
    if name == "raster":
        from hwangmod.render.raster_engine import RasterEngine

        return RasterEngine(render_cfg)
    if name == "cycles":
        from hwangmod.render.blender import BlenderRenderer

        return BlenderRenderer(render_cfg)
    raise ValueError(f"unknown render engine {name!r} (known: {', '.join(ENGINES)})")
