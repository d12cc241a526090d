"""Meshes: clean raw scans into BOP models, generate citrus, leaves and branches, compute models_info
entries. Units: mm (a raw scan may be in m, cm or mm; ``prepare`` converts), model frame centred on the
3D bounding box with the fruit's stem axis along +Z.

Owns: tolerant reading of scanner files (PLY/OBJ/STL, io.py), the scan-cleaning pipeline (prepare.py:
pymeshlab, fast-simplification), models_info geometry (info.py: diameter, bounding box, symmetries),
procedural meshes (procedural.py), the repository's default meshes (assets.py) and ``hwangmod mesh``
(cli.py).

May import: the standard library, numpy, scipy, trimesh, pymeshlab and fast-simplification (the last
two lazily, so importing hwangmod.mesh stays light); hwangmod.core.errors, geometry, classes; hwangmod.bop
for the BOP model PLY (bop/ply.py: MeshData, writing, strict reading), models_info JSON and every file
or folder name (bop/layout.py). Not scene/, render/ or farm/: they use meshes, never the reverse.
"""
