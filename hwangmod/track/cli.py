"""The ``hwangmod track`` command: SORT + harvest order / mode over the sequences of a split.

Thin: parse, call :mod:`hwangmod.track.run`, print, return the exit code. Library imports happen inside
:func:`run`, so building the parser costs nothing.
"""

from __future__ import annotations

from hwangmod.core.errors import HwangmodError


def add_parser(sub) -> None:
    """Register ``track`` on the argparse subparsers object ``sub``."""
    p = sub.add_parser("track", help="SORT tracking + harvest order / mode over the sequences of a split")
    p.add_argument("dataset", help="BOP dataset with sequences (a job with [sequence])")
    p.add_argument("--split", required=True, help="the split to track, e.g. train_pbr")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--detections", metavar="RESULTS.csv", help="BOP19 results as detections")
    src.add_argument("--from-gt", action="store_true", help="detections from the ground truth (with --noise)")
    p.add_argument("--noise", type=float, default=0.0, help="--from-gt: box noise sigma in px")
    p.add_argument("--drop", type=float, default=0.0, help="--from-gt: probability of dropping a detection")
    p.add_argument("--seed", type=int, default=0, help="--from-gt: seed of the noise and drops")
    p.add_argument("--out", required=True, help="output folder (MOT files, modes)")
    p.add_argument("--max-age", type=int, default=1, help="SORT: frames a track lives without a match")
    p.add_argument("--min-hits", type=int, default=3, help="SORT: matches before a track is reported")
    p.add_argument("--iou", type=float, default=0.3, help="SORT: least IoU of a match")
    p.add_argument("--threshold-mm", type=float, default=300.0, help="harvest range")
    p.add_argument("--hysteresis-mm", type=float, default=0.0, help="harvest mode: margin around --threshold-mm before the mode flips")
    p.add_argument("--render-video", metavar="OUT", help="draw boxes, ids, harvest numbers and mode (PNG + GIF)")
    p.set_defaults(func=run)


def run(args) -> int:
    from hwangmod.evaluate.data import load_split
    from hwangmod.track import run as track_run

    if not 0 <= args.drop < 1 or args.noise < 0 or args.max_age < 0 or args.min_hits < 0 or not 0 < args.iou < 1:
        raise HwangmodError("need 0 <= --drop < 1, --noise >= 0, --max-age >= 0, --min-hits >= 0, 0 < --iou < 1")
    if args.threshold_mm <= 0 or args.hysteresis_mm < 0:
        raise HwangmodError("need --threshold-mm > 0 and --hysteresis-mm >= 0")
    gt = load_split(args.dataset, args.split)
    if args.from_gt:
        dets = track_run.detections_from_gt(gt, args.noise, args.drop, args.seed)
    else:
        from hwangmod.evaluate.results import load_results

        dets = track_run.detections_from_results(load_results(args.detections), gt)
    res = track_run.track_split(gt, dets, args.out, args.max_age, args.min_hits, args.iou, args.threshold_mm,
                                args.hysteresis_mm)
    frames = sum(len(r["modes"]) for r in res.values())
    modes = track_run.mode_counts(res)
    print(f"tracked {len(res)} sequences, {frames} frames -> {args.out}/{args.split}; modes: "
          + ", ".join(f"{k} {v}" for k, v in sorted(modes.items())))
    if args.render_video:
        paths = track_run.draw_frames(gt, res, args.render_video)
        print(f"drew {len(paths)} files -> {args.render_video}")
    return 0
