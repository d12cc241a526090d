"""The single source of the BOP format: everything a dataset folder holds, and nothing else.

* :mod:`~hwangmod.bop.layout` — every file and folder name and path (DatasetLayout, SceneLayout);
* :mod:`~hwangmod.bop.jsonio` — toolkit-byte-exact JSON and the typed loaders of each file;
* :mod:`~hwangmod.bop.dataset` — loaders over a scene or a dataset (load_scene, load_models, scene_tracks,
  min_visib_fract) and the "same models?" check of merge and mix;
* :mod:`~hwangmod.bop.ply` — BOP model PLYs (write, strict toolkit-style read);
* :mod:`~hwangmod.bop.images` — rgb / depth / mask images (16-bit depth clipped, never wrapped);
* :mod:`~hwangmod.bop.gt_info`, :mod:`~hwangmod.bop.coco`, :mod:`~hwangmod.bop.valid_poses`,
  :mod:`~hwangmod.bop.targets` — the toolkit's rules for the derived files;
* :mod:`~hwangmod.bop.stem` — the stem axis, point and pixel of an instance, derived from pose and model (no file);
* :mod:`~hwangmod.bop.writer` — writing a scene folder and the split files from finished annotations
  (explicit arguments; no job spec, no annotation: that is hwangmod.annotate.masks).

Units as in the files: mm, OpenCV camera frame. May import only the bottom layer (hwangmod.core.boxes, geometry,
atomic, errors, classes) and never a package above it. See docs/format.md and
shared/reference/bop-format.md; nothing outside this package spells a BOP file name.
"""

from hwangmod.bop.layout import DatasetLayout, SceneLayout, is_pbr_split  # noqa: F401
