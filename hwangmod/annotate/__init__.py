"""Annotation: masks from poses, and the real-image path.

Owns: the one annotator of every image, renderer or camera (masks.py: amodal and visible masks and
gt_info from camera-frame poses, models and an instance pass); camera calibration (calibrate.py); 2D–3D
poses with solvePnP (pnp.py); adding labelled real images to a BOP split (label.py); the browser labelling
UI (``annotate ui``: session.py the API's logic, modelview.py the model pane's renders and picking, ui.py
the HTTP server, static/ the page).

May import: numpy, OpenCV, scipy (lazily), the standard library's http.server, hwangmod.core.geometry, hwangmod.core.raster, hwangmod.bop, hwangmod.core.errors (and
hwangmod.compose for the commands in cli.py) — never scene/ (its index-pass ids, scene/index_pass.py, aside), render/ or farm/ (farm/runner.py calls into annotate, not the other way)."""
