"""``hwangmod validate DIR``: argument parsing and printing; the checks live in the library.

Exit codes: 0 no errors (warnings allowed), 1 errors found, 2 the command could not run (raised as
HwangmodError and reported by hwangmod.cli). Imports nothing heavy at module level.
"""

from __future__ import annotations

import json
import os
import sys

from hwangmod.validate.report import DECODE_SAMPLE


def add_parser(sub) -> None:
    """Register the ``validate`` subcommand on an argparse subparsers object."""
    p = sub.add_parser("validate", help="check a BOP dataset against every rule (exit 1 on findings)")
    p.add_argument("dataset", help="BOP dataset folder (its root: models/ and the split folders)")
    p.add_argument("--split", action="append", help="split(s) to check (default: all)")
    p.add_argument("--json", action="store_true",
                   help="print the report as JSON (findings with file, severity, message; counts) instead of lines")
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="processes (default: all CPUs)")
    p.add_argument("--sample", type=int, help="check K random images per scene")
    p.add_argument("--depth-tol", type=float, default=2.0, help="mm tolerance of the depth check")
    p.add_argument("--deep", action="store_true", help="fully decode and verify every image file")
    p.add_argument("--decode-sample", type=int, default=DECODE_SAMPLE, metavar="N",
                   help=f"fully decode the files of N images per split, spread over the scenes (default {DECODE_SAMPLE})")
    p.set_defaults(func=run)


def run(args) -> int:
    """Validate ``args.dataset`` and print every finding and a summary line (or ``--json``)."""
    from hwangmod.validate import validate_dataset

    report = validate_dataset(args.dataset, args.split, workers=args.workers, sample=args.sample,
                              depth_tol=args.depth_tol, progress=not args.json and sys.stderr.isatty(),
                              deep=args.deep, decode_sample=args.decode_sample)
    if args.json:
        print(json.dumps(report.to_json(), indent=1))
    else:
        for f in report.findings:
            print(f.line())
        print(report.summary_line())
    return 1 if report.errors else 0
