"""What a scene is and how one is drawn at random. numpy/scipy only: no bpy here.

Owns: ``spec`` (the SceneSpec contract between sampler and renderers, index-pass ids, ``posed_meshes``,
``SamplingInputs``), ``sampler`` (seeded fruit/occluder/light/background/view sampling), ``presets``
(scenes/*.toml schema), ``assets`` (the meshes a scene is built from, collision shapes; generated occluders
by their generator), ``tree`` and ``ground`` (procedural citrus tree and ground meshes, pure numpy) and
``orchard`` (the orchard layout: tree, hanging fruit, neighbour trees, ground, alley cameras).
May import: hwangmod.bop (models and JSON I/O), hwangmod.core.geometry, hwangmod.core.raster, hwangmod.core.classes,
hwangmod.core.config, hwangmod.core.errors. Not farm/, render/ or anything above them.
"""
