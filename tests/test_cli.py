"""The ``hwangmod`` command line as a whole: the command list, every ``--help``, one-line errors per
package, README command lines, and that building the parser loads no heavy extra (bpy, torch, dask).

Expected values are written out by hand (the command list and help lines as they were before the CLI
was split into per-package modules), not read back from the parser under test.
"""

from __future__ import annotations

import argparse
import re
import shlex
import subprocess
import sys

import pytest

from conftest import REPO
from hwangmod.cli import build_parser, main

# ``hwangmod --help``: command -> help line, in the listed order.
TOP_COMMANDS = [
    ("mesh", "prepare scanned meshes; generate citrus, leaves, branches"),
    ("render", "render a job spec into a BOP dataset"),
    ("validate", "check a BOP dataset against every rule (exit 1 on findings)"),
    ("stats", "class, occlusion, distance and box statistics of a BOP dataset"),
    ("jobs", "render job book-keeping"),
    ("merge", "merge datasets rendered into separate folders"),
    ("eval", "evaluate pose estimates, ripeness recognition, tracking"),
    ("track", "SORT tracking + harvest order / mode over the sequences of a split"),
    ("train", "train the bundled EfficientPose on a BOP dataset (needs hwangmod[train])"),
    ("predict", "BOP19 results of a trained model on a split"),
    ("e2e", "render, train, predict, evaluate: the end-to-end proof"),
    ("calibrate", "camera intrinsics and distortion from checkerboard images"),
    ("annotate", "label real images with solvePnP poses"),
    ("mix", "a split mixed from several sources by ratio (e.g. virtual 7 : real 3)"),
    ("split", "divide a split's scenes into parts (e.g. train:80 val:20)"),
    ("export", "a BOP dataset as YOLO, COCO, Linemod or WebDataset shards"),
]
# Every runnable command path (top-level commands and their verbs).
COMMAND_PATHS = [
    "mesh", "mesh prepare", "mesh citrus", "mesh leaf", "mesh branch", "render", "validate", "stats",
    "jobs", "jobs status", "merge", "eval", "eval poses", "eval ripeness", "eval tracking", "track",
    "train", "predict", "e2e", "calibrate", "annotate", "annotate add", "annotate check", "annotate ui", "mix", "split",
    "export", "export yolo", "export coco", "export linemod", "export webdataset",
]


def _run_module(*argv, code=""):
    cmd = [sys.executable, "-c", code] if code else [sys.executable, "-m", "hwangmod", *argv]
    return subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=120,
                          env={"PATH": "/usr/bin:/bin", "COLUMNS": "200"})


def _parser_paths(parser, prefix=()):
    """Every command path the parser accepts (walks the subparsers)."""
    out = []
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sp in action.choices.items():
                out.append(" ".join((*prefix, name)))
                out.extend(_parser_paths(sp, (*prefix, name)))
    return out


def test_top_help_lists_commands_in_order():
    r = _run_module("--help")
    assert r.returncode == 0, r.stderr
    metavar = "{" + ",".join(name for name, _ in TOP_COMMANDS) + "}"
    assert f"[--version] {metavar} ..." in r.stdout
    listed = re.findall(r"^    (\S+) +(\S.*)$", r.stdout, re.M)
    assert listed == TOP_COMMANDS


def test_parser_has_exactly_the_known_commands():
    assert sorted(_parser_paths(build_parser())) == sorted(COMMAND_PATHS)


@pytest.mark.parametrize("path", COMMAND_PATHS)
def test_every_command_help_exits_0(path, capsys):
    with pytest.raises(SystemExit) as exc:
        main([*path.split(), "--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith(f"usage: hwangmod {path} ")


# The smallest valid argv of each runnable command, and the module that runs it (the package's cli).
LEAVES = {
    "mesh prepare": (["x.ply"], "hwangmod.mesh.cli"), "mesh citrus": (["x.ply"], "hwangmod.mesh.cli"),
    "mesh leaf": (["x.ply"], "hwangmod.mesh.cli"), "mesh branch": (["x.ply"], "hwangmod.mesh.cli"),
    "render": (["j.toml"], "hwangmod.farm.cli"), "jobs status": (["j.toml"], "hwangmod.farm.cli"),
    "merge": (["o", "a"], "hwangmod.farm.cli"),
    "validate": (["d"], "hwangmod.validate.cli"), "stats": (["d"], "hwangmod.stats.cli"),
    "eval poses": (["r.csv", "--dataset", "d", "--split", "s"], "hwangmod.evaluate.cli"),
    "eval ripeness": (["r.csv", "--dataset", "d", "--split", "s"], "hwangmod.evaluate.cli"),
    "eval tracking": (["t", "--dataset", "d", "--split", "s"], "hwangmod.evaluate.cli"),
    "track": (["d", "--split", "s", "--from-gt", "--out", "o"], "hwangmod.track.cli"),
    "train": (["d", "--out", "o"], "hwangmod.pose.cli"), "predict": (["r", "d", "--out", "o.csv"], "hwangmod.pose.cli"),
    "e2e": ([], "hwangmod.pose.cli"),
    "calibrate": (["a.png", "--board", "9x6", "--square", "25"], "hwangmod.annotate.cli"),
    "annotate add": (["d", "--image", "i", "--camera", "c", "--points", "p"], "hwangmod.annotate.cli"),
    "annotate check": (["d", "--out", "o"], "hwangmod.annotate.cli"),
    "annotate ui": (["d", "--images", "i", "--camera", "c"], "hwangmod.annotate.cli"),
    "mix": (["o", "--source", "a:b:1", "--total", "1"], "hwangmod.annotate.cli"),
    "split": (["d", "--split", "s", "--into", "a:50"], "hwangmod.annotate.cli"),
    "export yolo": (["d", "o"], "hwangmod.export.cli"), "export coco": (["d", "o"], "hwangmod.export.cli"),
    "export linemod": (["d", "o"], "hwangmod.export.cli"), "export webdataset": (["d", "o"], "hwangmod.export.cli"),
}


def test_leaves_cover_every_command():
    groups = {p.split()[0] for p in LEAVES if " " in p}
    assert sorted([*LEAVES, *groups]) == sorted(COMMAND_PATHS)


@pytest.mark.parametrize("path", sorted(LEAVES))
def test_every_command_runs_from_its_package_cli(path):
    argv, module = LEAVES[path]
    args = build_parser().parse_args([*path.split(), *argv])
    assert args.cmd == path.split()[0]
    assert callable(args.func) and args.func.__module__ == module
    # each package's commands that do different things run different functions (a copy-paste slip in
    # set_defaults would send one command to another's)
    if path in ("train", "predict", "e2e"):
        assert args.func.__name__ == f"run_{path}"


def test_e2e_defaults_are_the_documented_ones():
    a = build_parser().parse_args(["e2e"])
    assert (a.preset, a.steps, a.real_test, a.input, a.budget_min, a.seed) == ("orchard", None, None, None, 15.0, 0)
    a = build_parser().parse_args(["e2e", "--preset", "volume", "--steps", "40", "--real-test", "photos"])
    assert (a.preset, a.steps, a.real_test) == ("volume", 40, "photos")


# One ordinary mistake per package: (argv, text the single stderr line must contain).
BAD_INPUT = {
    "mesh": (["mesh", "citrus", "{tmp}/fruit.obj"], "output must be a .ply file"),
    "farm render": (["render", "jobs/demo.toml", "--max-scenes", "0"], "--max-scenes must be at least 1, got 0"),
    "farm jobs": (["jobs", "status", "{tmp}/missing.toml"], "missing.toml: file not found"),
    "farm merge": (["merge", "{tmp}/out", "{tmp}/nope"], "nope: source dataset not found"),
    "validate": (["validate", "{tmp}/none"], "none: dataset folder not found"),
    "stats": (["stats", "{tmp}/none"], "none: dataset folder not found"),
    "evaluate": (["eval", "poses", "{tmp}/r.csv", "--dataset", "{tmp}", "--split", "test"], "r.csv: file not found"),
    "track": (["track", "{tmp}", "--split", "s", "--from-gt", "--out", "{tmp}/o", "--drop", "2"],
              "need 0 <= --drop < 1"),
    "pose": (["train", "{tmp}", "--out", "{tmp}/run", "--epochs", "0"], "--epochs >= 1"),
    "pose e2e steps": (["e2e", "--out", "{tmp}/e", "--steps", "0"], "--steps must be at least 1, got 0"),
    "pose e2e real-test": (["e2e", "--out", "{tmp}/e", "--real-test", "{tmp}/none"], "none: --real-test folder not found"),
    "pose e2e no coco": (["e2e", "--out", "{tmp}/e", "--real-test", "{tmp}"],
                         "exactly one COCO instances file"),
    "pose e2e assets": (["e2e", "--out", "{tmp}/e", "--assets", "{tmp}"], "has no scenes/: pass --assets DIR"),
    "annotate calibrate": (["calibrate", "{tmp}/a.png", "--board", "zz", "--square", "25"],
                           "--board must be COLSxROWS"),
    "annotate split": (["split", "{tmp}", "--split", "s", "--into", "a:b"], "--into parts are NAME:PERCENT, got 'a:b'"),
    "annotate mix": (["mix", "{tmp}/m", "--source", "bad", "--total", "3"], "--source must be DIR:SPLIT:WEIGHT"),
    "annotate ui": (["annotate", "ui", "{tmp}/ds", "--images", "{tmp}/none", "--camera", "{tmp}/camera.json"],
                    "none: image folder not found"),
    "export": (["export", "yolo", "{tmp}/none", "{tmp}/out"], "none: dataset folder not found"),
}


@pytest.mark.parametrize("case", sorted(BAD_INPUT))
def test_bad_input_is_one_line_and_exit_2(case, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(REPO)
    argv, text = BAD_INPUT[case]
    if case.startswith("pose"):
        pytest.importorskip("torch")  # without torch the line names the missing extra instead
    rc = main([a.replace("{tmp}", str(tmp_path)) for a in argv])
    err = capsys.readouterr().err
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("hwangmod: error: ") and text in lines[0], err


def test_entry_point_bad_input_has_no_traceback(tmp_path):
    r = _run_module("validate", str(tmp_path / "none"))
    assert r.returncode == 2
    assert r.stderr == f"hwangmod: error: {tmp_path / 'none'}: dataset folder not found\n"
    assert r.stdout == ""


def test_building_the_parser_imports_no_heavy_extra():
    code = ("import sys, hwangmod.cli as c; c.build_parser(); "
            "print(sorted(m for m in ('bpy', 'torch', 'dask', 'distributed') if m in sys.modules))")
    r = _run_module(code=code)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[]"


def _readme_commands():
    text = (REPO / "README.md").read_text()
    lines = re.findall(r"^(?:\.venv/bin/)?hwangmod (.+)$", text, re.M)
    return [shlex.split(line.split("  #")[0]) for line in lines]


def test_readme_command_lines_parse():
    cmds = _readme_commands()
    assert len(cmds) >= 14  # the quick start
    assert {c[0] for c in cmds} >= {"mesh", "render", "jobs", "validate", "stats", "merge", "eval", "track",
                                    "e2e", "calibrate", "mix"}
    ap = build_parser()
    for argv in cmds:
        args = ap.parse_args(argv)
        assert args.cmd == argv[0] and callable(args.func), argv
