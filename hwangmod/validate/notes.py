"""What a run did not check, and what the tolerant rules for other tools' datasets let pass: the notes
and summary warnings of a run, one finding per kind and split (never one per image).

Per split, from the scenes' tallies (:meth:`hwangmod.validate.report.Sink.tally`):

* ``absent_gt_info`` / ``absent_depth`` / ``absent_masks`` / ``absent_coco`` — optional files a scene lacks (other tools'
  datasets only; in hwangmod's they are errors or, for COCO, a warning) and the checks skipped;
* ``chunk_scenes`` — scene folders that are chunks of several physical scenes (BlenderProc);
* ``shared_visib`` — pixels two instances' mask_visib share within the toolkit's depth-test delta;
* ``near_rotation`` — cam_R_m2c that are rotations only to :data:`hwangmod.bop.rotations.NEAR_TOL`
  (one **warning**: eval, export and BopDataset use the nearest rotation);
* hwangmod's valid-poses files absent from another tool's dataset (their checks skipped).

Per dataset: ``models_eval_info`` (a warning: models_eval/ models_info within the resampling
tolerance of its meshes) and an absent models_eval/ (evaluation then uses models/).
"""

from __future__ import annotations

from hwangmod.bop import layout, rotations
from hwangmod.validate.amodal import DEPTH_TEST_DELTA_MM
from hwangmod.validate.models import EVAL_INFO_TOL
from hwangmod.validate.report import Sink

D, M, MV = layout.DEPTH_DIR, layout.MASK_DIR, layout.MASK_VISIB_DIR


def dataset_notes(root, exact: bool, sink: Sink) -> None:
    """The dataset-level notes and warnings (after the model checks, whose tallies they read)."""
    dl = layout.DatasetLayout(root)
    t = sink.tallies.pop("models_eval_info", None)
    if t:
        sink.warning(dl.models_info(layout.MODELS_EVAL),
                     f"{t[0]} values differ from the models_eval/ meshes by up to {100 * t[1]:.2f}% of the diameter "
                     f"({t[2]}; within the {100 * EVAL_INFO_TOL:g}% that resampled evaluation meshes explain: the "
                     f"file is probably a copy of {layout.MODELS}/'s; evaluation normalises by these diameters)")
    if not exact and not dl.models_dir(layout.MODELS_EVAL).is_dir():
        sink.note(dl.models_dir(layout.MODELS_EVAL), f"{layout.MODELS_EVAL}/ is absent (optional): evaluation "
                  f"uses {layout.MODELS}/")


def split_notes(root, split: str, tallies: dict, visib: dict, exact: bool, sink: Sink) -> None:
    """The notes and warnings of one split from its scenes' summed ``tallies``."""
    dl = layout.DatasetLayout(root)
    where = dl.split_dir(split)
    n_scenes = len(dl.scene_ids(split))

    def count(key):
        return tallies.get(key, [0, 0, ""])

    n = count("absent_gt_info")[0]
    if n:
        sink.note(where, f"{layout.SCENE_GT_INFO} is absent in {n} of {n_scenes} scenes (optional): the gt_info "
                  f"rules, the COCO ignore flag, the behind-the-camera rule and those scenes' test targets are "
                  f"skipped there; masks and depth are still checked against the models")
    n = count("absent_depth")[0]
    if n:
        sink.note(where, f"{D}/ is absent in {n} of {n_scenes} scenes (optional): px_count_valid, the depth "
                  f"agreement of visible pixels and the too-small mask_visib check are skipped there")
    n = count("absent_masks")[0]
    if n:
        sink.note(where, f"{M}/ or {MV}/ is absent in {n} of {n_scenes} scenes (optional): the mask, projection, "
                  f"overlap and COCO checks are skipped there; gt_info (px_count_all, bbox_obj, bbox_visib, "
                  f"visib_fract) is checked against the models re-rasterised at the GT pose")
    n = count("absent_coco")[0]
    if n:
        sink.note(where, f"{layout.SCENE_GT_COCO} is absent in {n} of {n_scenes} scenes (optional): the COCO "
                  f"checks are skipped there")
    n, worst, at = count("chunk_scenes")
    if n:
        sink.note(where, f"{n} scene folders are chunks of several physical scenes (up to {worst:.0f}, in {at}): "
                  f"the static-world rule is applied within each physical scene (views in which most objects "
                  f"keep their world pose)")
    n, worst, at = count("shared_visib")
    if n:
        pairs = count("shared_visib_pairs")[0]
        sink.note(where, f"{n:.0f} pixels are visible for two instances ({pairs:.0f} pairs, at most {worst:.0f} "
                  f"pixels: {at}): allowed in a dataset hwangmod did not write, since the toolkit's depth test "
                  f"(delta {DEPTH_TEST_DELTA_MM:g} mm) marks them visible for both models")
    n, worst, at = count("near_rotation")
    if n:
        total = sum(len(lst) for ims in visib.values() for lst in ims.values())
        sink.warning(where, f"{n} of {total} cam_R_m2c are rotations only to within {rotations.NEAR_TOL:g} "
                     f"(max(|R Rᵀ − I|, |det − 1|) > {rotations.STRICT_TOL:g}; worst {worst:.3g}, {at}): rounded "
                     f"values of another tool; eval, export and BopDataset use the nearest rotation")
    if not exact:
        sids = dl.scene_ids(split)
        if not dl.valid_poses_summary(split).exists() and not any(dl.scene(split, s).valid_poses.exists() for s in sids):
            sink.note(where, f"hwangmod's {layout.VALID_POSES_TXT} / {layout.VALID_POSES_SUMMARY} are absent "
                      f"(not a BOP file): their checks are skipped")
