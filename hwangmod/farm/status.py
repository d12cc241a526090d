"""``hwangmod jobs status JOB``: scenes done / total, images, images/hour, ETA, failed scenes.

Reads only the output folder, through :mod:`hwangmod.farm.bookkeeping`: complete scene folders, temporary
folders of scenes in progress, and the book-keeping in ``<out>/.hwangmod/<split>/`` (done records' timings,
failed scenes' error lines). A split is
finalized when every scene is complete and its valid-poses summary exists.
Images/hour is the job's aggregate rate over the span of the recorded scenes (all shards together).
"""

from __future__ import annotations

from hwangmod.bop.layout import DatasetLayout
from hwangmod.farm import bookkeeping as bk
from hwangmod.farm.job import JobSpec, load_job


def job_status(job, out=None, scenes=None, seed=None) -> dict:
    spec: JobSpec = job if isinstance(job, JobSpec) else load_job(job, out=out, scenes=scenes, seed=seed)
    split, total, views = spec.job["split"], spec.job["scenes"], spec.job["views"]
    done = bk.complete_scenes(spec)
    dl = DatasetLayout(spec.out)
    recs = [r for r in bk.done_records(spec.out, split) if r.get("scene") in done]
    failed = {k: line for k, line in bk.failures(spec.out, split).items() if k not in done}
    running = bk.scenes_in_progress(dl.split_dir(split))
    rate = None
    if recs:
        span = max(r["finished"] for r in recs) - min(r["started"] for r in recs)
        imgs = sum(r["images"] for r in recs)
        rate = imgs / span * 3600 if span > 0 else None
    left_images = (total - len(done)) * views
    return {
        "job": str(spec.path), "output": str(spec.out), "split": split,
        "scenes_total": total, "scenes_done": len(done), "images_done": len(done) * views,
        "images_total": total * views, "images_per_hour": rate,
        "eta_s": left_images / rate * 3600 if rate and left_images else (0.0 if not left_images else None),
        "in_progress": running, "failed": failed,
        "finalized": dl.valid_poses_summary(split).exists() and len(done) == total,
    }


def format_status(st: dict) -> str:
    pct = 100.0 * st["scenes_done"] / st["scenes_total"] if st["scenes_total"] else 100.0
    rate = "-" if st["images_per_hour"] is None else f"{st['images_per_hour']:.0f}"
    eta = "-" if st["eta_s"] is None else _hms(st["eta_s"])
    lines = [f"{st['output']}/{st['split']}: {st['scenes_done']}/{st['scenes_total']} scenes ({pct:.0f}%), "
             f"{st['images_done']}/{st['images_total']} images, {rate} images/h, ETA {eta}"
             + (", finalized" if st["finalized"] else "")]
    if st["in_progress"]:
        lines.append(f"in progress (or left by a killed run): scenes {', '.join(map(str, st['in_progress'][:10]))}")
    for k, err in sorted(st["failed"].items()):
        lines.append(f"failed scene {k}: {err}")
    return "\n".join(lines)


def _hms(s: float) -> str:
    s = int(round(s))
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}"
