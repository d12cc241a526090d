"""The ``hwangmod`` command: assembles each package's ``cli.add_parser`` and dispatches ``args.func``.

Each command lives beside its library (``hwangmod/<package>/cli.py``; ``from hwangmod import stats`` re-exports
``stats/cli.py``'s) with ``add_parser(sub)`` and thin run functions (parse, call the library, print, exit code).
This module only builds the top parser in the documented command order and runs the chosen command.

Exit codes: 0 ok, 1 a check found problems, 2 the command could not run (bad input, missing extra).
Every ordinary mistake is a HwangmodError, printed as one line without a traceback.
Importing this module (and so ``hwangmod --help``) loads no bpy, torch or dask: the package CLIs import
their libraries inside the run functions.
"""

from __future__ import annotations

import argparse
import os
import sys

from hwangmod import __version__, stats
from hwangmod.annotate import cli as annotate_cli
from hwangmod.core.errors import HwangmodError
from hwangmod.evaluate import cli as evaluate_cli
from hwangmod.export import cli as export_cli
from hwangmod.farm import cli as farm_cli
from hwangmod.mesh import cli as mesh_cli
from hwangmod.pose import cli as pose_cli
from hwangmod.track import cli as track_cli
from hwangmod.validate import cli as validate_cli


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with every command registered; each sets ``func`` to its run function."""
    ap = argparse.ArgumentParser(prog="hwangmod", description="Synthetic citrus 6D-pose data factory and BOP toolkit.")
    ap.add_argument("--version", action="version", version=f"hwangmod {__version__}")
    sub = ap.add_subparsers(dest="cmd", required=True)
    # the order ``hwangmod --help`` lists the commands in
    mesh_cli.add_parser(sub)
    farm_cli.add_parser(sub, ("render",))
    validate_cli.add_parser(sub)
    stats.add_parser(sub)
    farm_cli.add_parser(sub, ("jobs", "merge"))
    evaluate_cli.add_parser(sub)
    track_cli.add_parser(sub)
    pose_cli.add_parser(sub)
    annotate_cli.add_parser(sub)
    export_cli.add_parser(sub)
    sub.metavar = "{" + ",".join(sub.choices) + "}"  # names the commands in usage and in parse errors
    return ap


def quiet_opencv() -> None:
    """OpenCV's own ``[ WARN:0@…]`` lines (a file it cannot open, a PNG buffer it finds incomplete) are not
    the program's output: hwangmod reports those files itself. Errors only, for this process and its workers."""
    os.environ.setdefault("OPENCV_LOG_LEVEL", "ERROR")
    cv2 = sys.modules.get("cv2")
    if cv2 is not None:  # already imported (a library caller, the tests): the variable comes too late
        cv2.setLogLevel(2)  # LOG_LEVEL_ERROR


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    quiet_opencv()
    try:
        return args.func(args)
    except HwangmodError as err:
        print(f"hwangmod: error: {err}", file=sys.stderr)
        return err.exit_code
    except KeyboardInterrupt:
        print("hwangmod: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
