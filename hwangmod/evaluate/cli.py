"""The ``hwangmod eval`` command: ``poses`` (ADD(-S), BOP19 AR), ``ripeness`` (confusion), ``tracking`` (MOT).

Thin: parse, call :mod:`hwangmod.evaluate`, print (a report, or JSON with ``--json``), return the exit
code. Library imports happen inside the run functions, so building the parser costs nothing.
"""

from __future__ import annotations

import json
import sys

from hwangmod.core.errors import HwangmodError


def add_parser(sub) -> None:
    """Register ``eval`` and its subcommands on the argparse subparsers object ``sub``."""
    p = sub.add_parser("eval", help="evaluate pose estimates, ripeness recognition, tracking")
    es = p.add_subparsers(dest="eval_cmd", metavar="{poses,ripeness,tracking}", required=True)
    q = es.add_parser("tracking", help="MOTA, MOTP, IDF1, ID switches, fragmentations of hwangmod track output")
    q.add_argument("tracks", help="the --out folder of hwangmod track")
    q.add_argument("--dataset", required=True, help="the BOP dataset the tracks were made on")
    q.add_argument("--split", required=True, help="its split (the sequences)")
    q.add_argument("--json", action="store_true", help="print the metrics as JSON")
    for name, helptext in (("poses", "ADD, ADD-S, 5cm5deg, 2D, BOP19 AR (VSD, MSSD, MSPD)"),
                           ("ripeness", "ripe/unripe confusion, recall, precision, per-scene rates")):
        q = es.add_parser(name, help=helptext)
        q.add_argument("results", help="BOP19 results CSV")
        q.add_argument("--dataset", required=True, help="the BOP dataset with the ground truth")
        q.add_argument("--split", required=True, help="the split the results are for")
        q.add_argument("--json", action="store_true", help="print the metrics as JSON")
        if name == "poses":
            q.add_argument("--plots", metavar="OUT_DIR", help="write PNG plots (recall curves, error histograms) there")
            q.add_argument("--no-vsd", action="store_true", help="skip VSD (the slowest error)")
        else:
            q.add_argument("--iou", type=float, default=0.5, help="box IoU that makes a detection a match (default 0.5)")
            q.add_argument("--min-score", type=float, default=0.0, help="ignore estimates scored below this (default 0)")
    p.set_defaults(func=run)


def run(args) -> int:
    """``eval poses | ripeness | tracking``."""
    if args.eval_cmd == "tracking":
        return run_tracking(args)
    from hwangmod.evaluate.data import load_split
    from hwangmod.evaluate.results import load_results

    results = load_results(args.results)
    gt = load_split(args.dataset, args.split)
    if not results:
        from hwangmod.evaluate.results import nothing_found

        print(nothing_found(args.results), file=sys.stderr)
    if args.eval_cmd == "poses":
        from hwangmod.evaluate import poses

        rep = poses.evaluate_poses(results, gt, vsd=not args.no_vsd)
        if args.plots:
            for p in poses.write_plots(rep, args.plots):
                print(f"wrote {p}", file=sys.stderr)
        text = poses.format_report(rep)
        rep = {k: v for k, v in rep.items() if k != "instances"}
    else:
        from hwangmod.evaluate import ripeness

        if not 0 < args.iou <= 1:
            raise HwangmodError(f"--iou must be in (0, 1], got {args.iou}")
        rep = ripeness.evaluate_ripeness(results, gt, iou=args.iou, min_score=args.min_score)
        text = ripeness.format_report(rep)
    print(json.dumps(rep, indent=1, default=float) if args.json else text)
    return 0


def run_tracking(args) -> int:
    """``eval tracking``: MOT metrics of ``hwangmod track`` output against the split's tracking ground truth."""
    from hwangmod.evaluate import mot
    from hwangmod.evaluate.data import load_split

    per = mot.evaluate_tracking(load_split(args.dataset, args.split), args.tracks)
    tot = mot.combine(per)
    if args.json:
        print(json.dumps({"overall": tot, "per_sequence": per}, indent=1))
    else:
        print("MOTA {mota:.3f}  MOTP {motp:.3f}  IDF1 {idf1:.3f}  IDsw {num_switches}  Frag {num_fragmentations}  "
              "FN {num_misses}  FP {num_false_positives}  GT {num_objects}".format(**tot))
    return 0
