"""``hwangmod render``, ``hwangmod jobs status`` and ``hwangmod merge`` (thin: parse -> library -> print).

Exit codes: ``render`` 1 when a scene failed, else 0; ``jobs`` and ``merge`` 0. Module-level imports stay
light: the runner, the executors (and dask, inside the dask executor) load in the run functions.
"""

from __future__ import annotations

import sys

from hwangmod.bop.layout import CAMERA_JSON, MODEL_KINDS
from hwangmod.core.errors import HwangmodError

COMMANDS = ("render", "jobs", "merge")


def _add_render(sub) -> None:
    p = sub.add_parser("render", help="render a job spec into a BOP dataset")
    p.add_argument("job", help="jobs/*.toml")
    p.add_argument("--out", help="output dataset folder (overrides the job's)")
    p.add_argument("--scenes", type=int, help="number of scenes (overrides the job's)")
    p.add_argument("--seed", type=int, help="job seed, 0 or more (overrides the job's)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar (logs, CI)")
    p.add_argument("--force", action="store_true", help="render again the complete scenes that another job (seed, "
                   "preset, settings, library versions) made; without it such a folder is refused, nothing changed")
    f = p.add_argument_group("farm (docs/farm.md)")
    f.add_argument("--shard", metavar="I/N|auto", help="render scenes k with k mod N == I; 'auto' reads Slurm / "
                   "Kubernetes / AWS Batch array variables")
    f.add_argument("--shard-count", type=int, help="shard count for --shard auto (Kubernetes, AWS Batch)")
    f.add_argument("--max-scenes", type=int, help="stop after rendering this many scenes")
    g = f.add_mutually_exclusive_group()
    g.add_argument("--finalize", action="store_true",
                   help=f"only rebuild {CAMERA_JSON}, {MODEL_KINDS[0]}, summaries, targets")
    g.add_argument("--no-finalize", action="store_true", help="never rebuild the split files (default: when complete)")
    f.add_argument("--executor", choices=["inline", "local", "dask"], default="inline",
                   help="inline: this process; local: --workers shard processes; dask: tasks on --scheduler")
    f.add_argument("--workers", default="2", help="local executor: shard processes (default 2), or 'auto': workers "
                   "x Cycles threads from the core count (sets --threads too)")
    p.add_argument("--threads", type=int, help="Cycles threads per process (overrides [render] threads; 0 = all cores)")
    f.add_argument("--restart-every", type=int, default=50, help="local executor: restart a worker every M scenes")
    f.add_argument("--scheduler", help="dask executor: scheduler address, e.g. tcp://10.0.0.5:8786")
    f.add_argument("--shards", type=int, help="dask executor: number of shard tasks (default 4 per worker thread)")
    p.set_defaults(func=run_render)


def _add_jobs(sub) -> None:
    p = sub.add_parser("jobs", help="render job book-keeping")
    js = p.add_subparsers(dest="jobs_cmd", metavar="{status}", required=True)
    s = js.add_parser("status", help="scenes done / total, images/hour, ETA, failed scenes")
    s.add_argument("job", help="the job spec (jobs/*.toml) whose output to inspect")
    s.add_argument("--out", help="output dataset folder (as given to render, overrides the job's)")
    s.add_argument("--scenes", type=int, help="number of scenes (as given to render, overrides the job's)")
    s.add_argument("--json", action="store_true", help="print the status as JSON")
    p.set_defaults(func=run_jobs)


def _add_merge(sub) -> None:
    p = sub.add_parser("merge", help="merge datasets rendered into separate folders",
                       description="Merge datasets rendered into separate folders, finalised or not: shards rendered "
                       "with --shard I/N --out DIR merge as they are (docs/farm.md).")
    p.add_argument("out", help="the merged dataset folder (created)")
    p.add_argument("sources", nargs="+", metavar="DIR", help="dataset folders to merge, in order (shards of one job "
                   "keep their scene ids; others are renumbered in this order)")
    p.add_argument("--link", action="store_true", help="hard-link files instead of copying")
    p.set_defaults(func=run_merge)


_ADDERS = {"render": _add_render, "jobs": _add_jobs, "merge": _add_merge}


def add_parser(sub, commands=COMMANDS) -> None:
    """Register the farm commands named in ``commands`` (default: all, in this order) on ``sub``.

    hwangmod/cli.py registers ``render`` and ``jobs``/``merge`` at different places of the command list.
    """
    for name in commands:
        _ADDERS[name](sub)


def run_render(args) -> int:
    """Render (or only finalize) a job with the chosen executor; 1 when any scene failed."""
    from hwangmod.farm import executors
    from hwangmod.farm.job import load_job
    from hwangmod.farm.runner import finalize_job, render_job
    from hwangmod.farm.shards import resolve_shard

    if args.max_scenes is not None and args.max_scenes < 1:
        raise HwangmodError(f"--max-scenes must be at least 1, got {args.max_scenes}")
    if args.finalize:
        summary = finalize_job(args.job, out=args.out, scenes=args.scenes, seed=args.seed)
        print(f"finalized {summary.out}/{summary.split} from {summary.scenes_skipped} complete scenes")
        return 0
    progress = not args.no_progress
    if args.force and args.executor != "inline":
        raise HwangmodError("--force re-renders in this process: use it with --executor inline")
    ja = executors.JobArgs(args.job, args.out, args.scenes, args.seed, args.threads)
    if args.executor != "inline" and args.shard is not None:
        raise HwangmodError("--shard runs one shard in this process: use it with --executor inline")
    if args.executor == "local":
        if args.workers == "auto":
            workers, threads = executors.plan_workers()
            ja.threads = threads if args.threads is None else args.threads
            print(f"--workers auto: {workers} workers x {ja.threads} Cycles threads", file=sys.stderr)
        else:
            try:
                workers = int(args.workers)
            except ValueError:
                raise HwangmodError(f"--workers must be a whole number or 'auto', got {args.workers!r}") from None
        summary = executors.run_local(ja, workers, args.restart_every, progress=progress)
    elif args.executor == "dask":
        if not args.scheduler:
            raise HwangmodError("--executor dask needs --scheduler ADDRESS")
        summary = executors.run_dask(ja, args.scheduler, args.shards, progress=progress)
    else:
        shard = resolve_shard(args.shard, args.shard_count)
        job = load_job(args.job, out=args.out, scenes=args.scenes, seed=args.seed, threads=args.threads)
        summary = render_job(job, progress=progress, force=args.force,
                             shard=shard, max_scenes=args.max_scenes, finalize=False if args.no_finalize else "auto")
    print(summary.line())
    return 1 if summary.scenes_failed else 0


def run_jobs(args) -> int:
    """``jobs status``: progress of a job as a table or JSON."""
    import json

    from hwangmod.farm.status import format_status, job_status

    st = job_status(args.job, out=args.out, scenes=args.scenes)
    print(json.dumps(st, indent=1) if args.json else format_status(st))
    return 0


def run_merge(args) -> int:
    """Merge rendered dataset folders into ``args.out``."""
    from hwangmod.farm.merge import merge

    r = merge(args.out, args.sources, link=args.link)
    print(f"merged {r['sources']} datasets -> {r['output']}: "
          + ", ".join(f"{s} {n} scenes" for s, n in r["scenes"].items())
          + (" (parts of one job: scene ids kept)" if r["kept_ids"] else ""))
    if r["versions_differ"]:
        print("hwangmod: warning: the merged scenes were made with different library versions, so the same job "
              "would not give these bytes again: " + "; ".join(f"{k} {', '.join(v)}" for k, v in
                                                               r["versions_differ"].items()), file=sys.stderr)
    return 0
