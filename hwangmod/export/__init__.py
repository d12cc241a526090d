"""``hwangmod export``: a BOP dataset as the layouts other trainers read.

* :mod:`~hwangmod.export.yolo` — Ultralytics YOLO (detect / segment), split by scene;
* :mod:`~hwangmod.export.coco` — one COCO instances file per split (Detectron2, MMDetection, pycocotools);
* :mod:`~hwangmod.export.linemod` — the Linemod_preprocessed layout of EfficientPose / DenseFusion;
* :mod:`~hwangmod.export.webdataset` — tar shards (read back by :mod:`hwangmod.export.webdataset_reader`).

Every exporter reads the dataset through :mod:`hwangmod.bop` (layouts, ``load_scene``, ``dataset_classes``)
and names classes by the paper's index (ripe 0, unripe 1). Units as in BOP: mm, OpenCV camera frame.
"""

from hwangmod.core.lazy import lazy_exports

__getattr__, __dir__ = lazy_exports(__name__, {
    "export_yolo": "yolo", "export_coco": "coco", "export_linemod": "linemod", "export_webdataset": "webdataset",
})
