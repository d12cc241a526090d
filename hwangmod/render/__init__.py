"""Rendering a SceneSpec: Cycles through bpy (the only package that imports bpy) or the bpy-free rasteriser.

Owns: ``blender`` (build a Blender scene from a spec, render each view's rgb/depth/index passes), ``exr``
(decode Cycles' multilayer EXR, no bpy), ``quality`` (PSNR/SSIM of a render against a reference, no bpy)
and ``raster_engine`` (the same passes from hwangmod.core.raster).
May import: numpy, scikit-image (quality, lazily), bpy/mathutils (blender only), OpenEXR, hwangmod.core.geometry,
hwangmod.core.raster, hwangmod.core.errors, hwangmod.bop (mesh data) and the spec's home in scene/ — ``scene.spec``,
``scene.index_pass``, ``scene.render_settings`` — never the sampler.
"""
