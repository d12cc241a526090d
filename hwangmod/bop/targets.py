"""Test targets as the toolkit's enumerate_test_targets.py defines them.

bop19: one entry per (scene, image, obj_id) with >= 1 instance of visib_fract >= 0.1; inst_count counts them.
bop24: one entry per image that has at least one such instance.
"""

from __future__ import annotations

from hwangmod.bop.jsonio import save_json
from hwangmod.bop.layout import DatasetLayout

TARGET_MIN_VISIB = 0.1


def targets_bop19(scenes: dict[int, tuple[dict, dict]]) -> list[dict]:
    out = []
    for sid in sorted(scenes):
        sgt, info = scenes[sid]
        for im_id in sorted(sgt):
            counts: dict[int, int] = {}
            for gt, gi in zip(sgt[im_id], info[im_id]):
                if gi["visib_fract"] >= TARGET_MIN_VISIB:
                    counts[gt["obj_id"]] = counts.get(gt["obj_id"], 0) + 1
            for o in sorted(counts):
                out.append({"im_id": int(im_id), "inst_count": counts[o], "obj_id": int(o), "scene_id": int(sid)})
    return out


def targets_bop24(scenes: dict[int, tuple[dict, dict]]) -> list[dict]:
    seen = {(t["scene_id"], t["im_id"]) for t in targets_bop19(scenes)}
    return [{"im_id": im, "scene_id": s} for s, im in sorted(seen)]


def write_targets(root, scenes) -> None:
    """Both target files at the dataset root; ``scenes``: {scene_id: (scene_gt, scene_gt_info)}."""
    dl = DatasetLayout(root)
    save_json(dl.targets("bop19"), targets_bop19(scenes))
    save_json(dl.targets("bop24"), targets_bop24(scenes))
