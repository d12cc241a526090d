"""The basics every hwangmod package uses; they import nothing of hwangmod outside ``core``.

* :mod:`~hwangmod.core.errors` — HwangmodError and its kinds (one line, a file, an exit code);
* :mod:`~hwangmod.core.config` — settings sections that validate themselves (Field, checks);
* :mod:`~hwangmod.core.exact` — machine-independent arithmetic (fixed-order products, fdlibm functions);
* :mod:`~hwangmod.core.geometry` — rotations, poses, projection (mm, OpenCV camera frame);
* :mod:`~hwangmod.core.boxes` — projected and mask boxes, IoU (BOP's [x, y, w, h] in pixels);
* :mod:`~hwangmod.core.raster` — a scanline rasteriser of projected meshes (the raster engine, masks);
* :mod:`~hwangmod.core.classes` — the citrus classes and ClassMap (obj_id -> class name);
* :mod:`~hwangmod.core.atomic` — atomic file writes;
* :mod:`~hwangmod.core.lazy` — lazy package exports (heavy imports only when used).
"""
