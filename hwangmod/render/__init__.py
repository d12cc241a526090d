"""Rendering a SceneSpec: Cycles through bpy (the only package that imports bpy) or the bpy-free rasteriser.

Owns: ``blender`` (build a Blender scene from a spec, render each view's rgb/depth/index passes), ``exr``
(decode Cycles' multilayer EXR, no bpy), ``quality`` (PSNR/SSIM of a render against a reference, no bpy)
and ``raster_engine`` (the same passes from hwangmod.core.raster).
May import: numpy, scikit-image (quality, lazily), bpy/mathutils (blender only), OpenEXR, hwangmod.core.geometry,
hwangmod.core.raster, hwangmod.core.errors, hwangmod.render_settings, hwangmod.bop (mesh data) and hwangmod.scene.spec —
the spec, never the sampler.
"""
