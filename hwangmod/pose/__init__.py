"""A small EfficientPose in pure PyTorch: the home of torch in hwangmod.

model.py (EfficientNet-style backbone with compound scaling, BiFPN, class / box / rotation / translation
heads), geometry.py (axis-angle, translation from centre + depth with K), losses.py (focal, smooth-L1,
transformation loss, stem-axis loss), augment.py (6D and colour augmentation), train.py, predict.py, and cli.py (the
``train``, ``predict`` and ``e2e`` commands; it imports torch only when a command runs, and hands this
package's Trainer and predict_split to the model-agnostic :func:`hwangmod.e2e.run_e2e`). docs/trainer.md
says what differs from the paper and why.

Units: poses in mm (model -> OpenCV camera), boxes [x1, y1, x2, y2] px (:mod:`hwangmod.core.boxes`). May import
torch, numpy, OpenCV, hwangmod.core.boxes / geometry / atomic / bop / data / e2e and hwangmod.evaluate
(models, results files); nothing outside pose/ imports it but hwangmod.cli. Besides this package only
``hwangmod.data.BopDataset.to_torch`` touches torch, on request.
"""
