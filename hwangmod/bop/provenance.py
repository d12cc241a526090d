"""Which generator made a dataset: hwangmod, or another tool (BlenderProc, the BOP benchmark's files).

hwangmod's writer leaves its own bookkeeping beside the BOP files: every scene folder it writes holds
``valid_poses.txt`` (and, when rendered, ``scene_spec.json``), and every finalised split holds
``valid_poses_summary.json``. Nothing else writes these files, so they are the stamp:

* :func:`scene_by_hwangmod` — a scene folder holds valid_poses.txt or scene_spec.json;
* :func:`dataset_by_hwangmod` — a split holds valid_poses_summary.json, or the first scene folder of a
  split is hwangmod's.

A rendered scene's ``scene_spec.json`` also records what its bytes depend on (``made_with``, written by
the farm's bookkeeping): :func:`scene_made_with` reads it, :func:`versions_differ` compares the library
versions of several scenes (``validate`` warns when a dataset's scenes differ; ``merge`` does the same).

Where the stamp is present, hwangmod's exact guarantees are checked (visible masks from the instance pass,
so no pixel is visible for two fruit; a static world per scene folder; rotations to 1e-4; fruit classes
by default). Elsewhere the BOP format's and its toolkit's rules apply (docs/validate.md lists both).
"""

from __future__ import annotations

import json
from pathlib import Path

from hwangmod.bop.layout import DatasetLayout, SceneLayout

HWANGMOD, OTHER = "hwangmod", "other"
MADE_WITH = "made_with"  # scene_spec.json's record of what the scene's bytes depend on (farm/bookkeeping.py)


def scene_by_hwangmod(sl: SceneLayout) -> bool:
    """Whether hwangmod's writer made this scene folder (its valid_poses.txt or scene_spec.json is there)."""
    return sl.valid_poses.exists() or sl.scene_spec.exists()


def dataset_by_hwangmod(root) -> bool:
    """Whether hwangmod made the dataset at ``root``: a split with its valid_poses_summary.json, or whose
    first scene folder is hwangmod's (:func:`scene_by_hwangmod`)."""
    dl = DatasetLayout(Path(root))
    for split in dl.splits():
        if dl.valid_poses_summary(split).exists():
            return True
        sids = dl.scene_ids(split)
        if sids and scene_by_hwangmod(dl.scene(split, sids[0])):
            return True
    return False


def generator(root) -> str:
    """:data:`HWANGMOD` or :data:`OTHER` for the dataset at ``root``."""
    return HWANGMOD if dataset_by_hwangmod(root) else OTHER


def scene_made_with(sl: SceneLayout) -> dict | None:
    """The ``made_with`` record of a scene folder's scene_spec.json; None where the file is absent,
    unreadable or has none (labelled real images, another tool's scenes)."""
    try:
        rec = json.loads(sl.scene_spec.read_text()).get(MADE_WITH)
    except (OSError, ValueError, AttributeError):
        return None
    return rec if isinstance(rec, dict) else None


def versions_differ(records) -> dict[str, list[str]]:
    """{package: sorted versions} for the packages whose version differs among ``made_with`` records (None
    entries and records without ``versions`` are skipped). The same rule as
    :func:`hwangmod.farm.bookkeeping.versions_differ`, here so that validate need not import the farm."""
    seen: dict[str, set] = {}
    for r in records:
        for name, v in ((r or {}).get("versions") or {}).items():
            seen.setdefault(name, set()).add(str(v))
    return {name: sorted(vs) for name, vs in seen.items() if len(vs) > 1}
