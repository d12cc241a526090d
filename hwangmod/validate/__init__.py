"""``hwangmod validate``: check any BOP dataset against every rule and list every finding.

Owns the checks (docs/validate.md lists each with an example) and nothing else: file names, JSON
loading and the format's rules come from :mod:`hwangmod.bop`; boxes from :mod:`hwangmod.core.boxes`. The
camera and the rasteriser that re-derive the masks are the validator's own (spans, zbuffer), never the
writer's. May import hwangmod.bop, boxes, geometry (rotation angles), errors and (lazily, for model
statistics) hwangmod.mesh.info; never render/, pose/ or farm/.

Modules, in check order:

* :mod:`~hwangmod.validate.report` — Finding, Report, the finding sink (severity ``error`` / ``warning``);
* :mod:`~hwangmod.validate.context` — the per-run / per-scene / per-image / per-instance context objects;
* :mod:`~hwangmod.validate.models` — models/ and models_eval/ against models_info;
* :mod:`~hwangmod.validate.scene_json` — JSON ids, camera and pose geometry, static world;
* :mod:`~hwangmod.validate.files` — every implied file exists, no stray files, image files complete;
* :mod:`~hwangmod.validate.pixels` — image sizes and types, masks, gt_info, projection, depth;
* :mod:`~hwangmod.validate.amodal` — the re-raster rules, over :mod:`~hwangmod.validate.zbuffer` (C) or
  :mod:`~hwangmod.validate.spans` (numpy; also the validator's camera);
* :mod:`~hwangmod.validate.nomask` — gt_info against the models where a dataset ships no masks;
* :mod:`~hwangmod.validate.coco` — scene_gt_coco against mask_visib;
* :mod:`~hwangmod.validate.split` — valid poses, the split summary, test targets (rebuilt independently
  of the writer), root and split folder contents;
* :mod:`~hwangmod.validate.notes` — one note / warning per kind and split: what was skipped, what the
  tolerant rules for other tools' datasets let pass;
* :mod:`~hwangmod.validate.runner` — :func:`validate_dataset` and the worker pool;

hwangmod's own datasets (:mod:`hwangmod.bop.provenance`) are held to its exact rules; other tools'
datasets to the BOP format's and its toolkit's (docs/validate.md has the table).
* :mod:`~hwangmod.validate.cli` — ``add_parser(sub)`` / ``run(args)``.

Exit codes of the command: 0 clean (no errors), 1 errors found, 2 the command could not run.
"""

from hwangmod.core.lazy import lazy_exports

__getattr__, __dir__ = lazy_exports(__name__, {
    "ERROR": "report", "WARNING": "report", "Finding": "report", "Report": "report",
    "check_scene": "runner", "validate_dataset": "runner",
})
