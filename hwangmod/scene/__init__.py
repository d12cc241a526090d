"""What a scene is and how one is drawn at random. numpy/scipy only: no bpy here.

Owns: ``spec`` (the SceneSpec contract between sampler and renderers, index-pass ids, ``posed_meshes``,
``SamplingInputs``), ``sampler`` (``sample_scene``: dispatches to a layout), ``layouts`` (the layouts by
name, each with its sampler and preset sections: volume, canopy, single over ``clutter``; orchard over
``orchard_fruit``), ``views`` (view checks), ``finish`` (the last draws and the spec), ``draws`` (seeded
generators), ``fruit`` (fruit kinds, stem-up poses), ``lights``, ``presets`` (scenes/*.toml schema),
``assets`` (the meshes a scene is built from, collision shapes; generated occluders by their generator),
``tree`` and ``ground`` (procedural citrus tree and ground meshes, pure numpy).
May import: hwangmod.bop (models and JSON I/O), hwangmod.core.geometry, hwangmod.core.raster, hwangmod.core.classes,
hwangmod.core.config, hwangmod.core.errors. Not farm/, render/ or anything above them.
"""
