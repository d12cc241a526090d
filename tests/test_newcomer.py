"""Issue 30, what a newcomer trips over: a DataLoader collate for varying fruit counts, no foreign noise
on the terminal, checks up front, help text for every flag, readable output, a Quick start that runs."""

from __future__ import annotations

import argparse
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from conftest import REPO, needs_bpy, write_job
from hwangmod.bop import images
from hwangmod.bop.layout import DatasetLayout
from hwangmod.cli import build_parser, main
from hwangmod.core.errors import FormatError
from hwangmod.data import BopDataset
from hwangmod.farm.runner import render_job
from hwangmod.render.device import nvidia_driver_present as device_driver

SPLIT = "train_pbr"


@pytest.fixture(scope="module")
def ds(tmp_path_factory):
    d = tmp_path_factory.mktemp("newcomer")
    job = write_job(d, "nc", scenes=3, views=2, width=96, height=72, extra='engine = "raster"\n')
    render_job(job, progress=False)
    return d / "out-nc"


def _run(argv, capsys):
    rc = main(argv)
    return rc, capsys.readouterr()


# ---------------------------------------------------------------- item 2: DataLoader collate


def test_collate_batches_bopdataset_items_with_varying_fruit_counts(ds):
    torch = pytest.importorskip("torch")
    torch.set_num_threads(1)
    from hwangmod.data import collate

    data = BopDataset(ds, SPLIT, size=(64, 48), masks=True)
    counts = [len(data[i]["obj_ids"]) for i in range(len(data))]
    assert len(set(counts)) > 1  # the default collate would fail on these
    loader = torch.utils.data.DataLoader(data, batch_size=4, shuffle=False, collate_fn=collate)
    seen = []
    for batch in loader:
        B = batch["image"].shape[0]
        assert batch["image"].shape == (B, 3, 48, 64) and batch["image"].dtype == torch.float32
        assert batch["K"].shape == (B, 3, 3) and batch["scene_id"].shape == (B,)
        for k, width in (("boxes", (4,)), ("R", (3, 3)), ("t", (3,)), ("masks_visib", (48, 64))):
            assert len(batch[k]) == B
            for v, n in zip(batch[k], [len(o) for o in batch["obj_ids"]]):
                assert tuple(v.shape) == (n, *width)
        seen += [len(o) for o in batch["obj_ids"]]
    assert seen == counts
    ref = data.to_torch(data[5])
    assert torch.equal(batch["image"][1], ref["image"]) and torch.equal(batch["boxes"][1], ref["boxes"])


def test_collate_batches_shard_items_and_refuses_mixed_sizes(ds, tmp_path, capsys):
    torch = pytest.importorskip("torch")
    torch.set_num_threads(1)
    from hwangmod.core.errors import HwangmodError
    from hwangmod.data import collate
    from hwangmod.export.webdataset_reader import ShardDataset

    out = tmp_path / "w"
    assert _run(["export", "webdataset", str(ds), str(out), "--shard-size", "4"], capsys)[0] == 0
    loader = torch.utils.data.DataLoader(ShardDataset(out, SPLIT).torch(), batch_size=3, collate_fn=collate)
    batches = list(loader)
    assert [b["image"].shape[0] for b in batches] == [3, 3]
    ref = BopDataset(ds, SPLIT)
    got = [len(o) for b in batches for o in b["obj_ids"]]
    assert got == [len(ref[i]["obj_ids"]) for i in range(len(ref))]
    with pytest.raises(HwangmodError, match="size=\\(W, H\\)"):
        collate([ref[0], BopDataset(ds, SPLIT, size=(48, 36))[0]])


# ---------------------------------------------------------------- item 3: noise that is not the program's


def _hwangmod(*argv, env=None):
    return subprocess.run([sys.executable, "-m", "hwangmod", *map(str, argv)], cwd=REPO, capture_output=True,
                          text=True, timeout=300, env={"PATH": "/usr/bin:/bin", **(env or {})})


def _cut(path, keep=2 / 3):
    b = Path(path).read_bytes()
    Path(path).write_bytes(b[: int(len(b) * keep)])


def test_calibrate_with_a_literal_glob_is_one_line_without_opencv_noise(tmp_path):
    r = _hwangmod("calibrate", tmp_path / "shots" / "*.png", "--board", "9x6", "--square", "25")
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr.count("\n") == 1 and "no file matches this pattern" in r.stderr and "WARN" not in r.stderr


def test_calibrate_expands_a_pattern_the_shell_left_alone(tmp_path, capsys):
    from test_real import _board_photo

    from hwangmod.core.geometry import look_at

    rng = np.random.default_rng(1)
    centre = np.array([9 * 25 / 2, 6 * 25 / 2, 0.0])
    for k in range(4):
        eye = centre + np.array([rng.uniform(-150, 150), rng.uniform(-120, 120), -rng.uniform(380, 520)])
        R, t = look_at(eye, centre, up=(0, -1, 0), roll_rad=rng.uniform(-0.3, 0.3))
        cv2.imwrite(str(tmp_path / f"board_{k}.png"), _board_photo(R, t, rng))
    _cut(tmp_path / "board_3.png")
    out = tmp_path / "camera.json"
    rc, cap = _run(["calibrate", str(tmp_path / "board_*.png"), "--board", "9x6", "--square", "25", "--out", str(out)],
                   capsys)
    assert rc == 0 and out.exists()
    assert cap.out.count("used ") == 3 and "board_3.png: not a readable image (truncated" in cap.out
    assert "warning" not in cap.err  # a good calibration gets no warning


def test_corrupt_images_are_reported_once_by_hwangmod_not_by_opencv(ds, tmp_path):
    bad = tmp_path / "bad"
    shutil.copytree(ds, bad)
    sl = DatasetLayout(bad).scene(SPLIT, 0)
    _cut(sl.find_rgb(0))
    _cut(sl.depth(1))
    _cut(sl.mask_visib(1, 0))
    r = _hwangmod("validate", bad)
    assert r.returncode == 1 and r.stderr == ""
    assert "truncated" in r.stdout
    for load in (lambda: images.load_rgb(sl.find_rgb(0)), lambda: images.load_depth(sl.depth(1), 1.0),
                 lambda: images.load_mask(sl.mask_visib(1, 0))):
        with pytest.raises(FormatError, match="not a readable image \\(truncated"):
            load()
    crc = bytearray(sl.mask(0, 0).read_bytes())
    crc[40] ^= 0xFF
    assert "CRC error" in images.damage(bytes(crc)) and images.damage(sl.mask(1, 1).read_bytes()) is None


@needs_bpy
def test_cycles_backend_noise_stays_off_the_terminal(tmp_path):
    code = ("import bpy; from hwangmod.render import device; "
            "prefs = bpy.context.preferences.addons['cycles'].preferences; "
            "[device._gpus(prefs, k) for k in ('CUDA', 'HIP')]; print('done')")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and r.stdout.strip().endswith("done"), r.stderr
    assert "initialization failed" not in r.stdout + r.stderr
    if not device_driver():
        job = write_job(tmp_path, "cuda", scenes=1, views=1, width=32, height=24, samples=1, extra='device = "cuda"\n')
        r = _hwangmod("render", job, "--no-progress")
        assert r.returncode == 2 and "no CUDA GPU" in r.stderr and "CUEW" not in r.stdout + r.stderr


# ---------------------------------------------------------------- item 4: checked up front


def test_mesh_prepare_writes_models_and_models_eval_inside_out(tmp_path, capsys, monkeypatch):
    from hwangmod.bop.ply import write_bop_ply
    from hwangmod.mesh import procedural

    scan = tmp_path / "scan.ply"
    write_bop_ply(scan, procedural.citrus_scan("ripe", seed=5, subdivisions=4), binary=True)
    monkeypatch.chdir(tmp_path)
    rc, cap = _run(["mesh", "prepare", str(scan), "--obj-id", "1", "--out", "my_models", "--target-faces", "800"],
                   capsys)
    assert rc == 0, cap.err
    X = tmp_path / "my_models"
    assert {p.relative_to(X).as_posix() for p in X.rglob("*") if p.is_file()} == {
        "models/obj_000001.ply", "models/models_info.json", "models_eval/obj_000001.ply", "models_eval/models_info.json"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["my_models", "scan.ply"]  # nothing outside X
    ds = tmp_path / "ds"  # a folder named models/ is a dataset's models folder: models_eval/ beside it
    assert _run(["mesh", "prepare", str(scan), "--out", str(ds / "models"), "--target-faces", "800"], capsys)[0] == 0
    assert (ds / "models" / "obj_000001.ply").exists() and (ds / "models_eval" / "models_info.json").exists()


def _fake_calibration(rms, k3):
    return {"width": 640, "height": 480, "K": np.array([[600.0, 0, 320], [0, 600, 240], [0, 0, 1]]),
            "dist": np.array([-0.1, 0.05, 0.0, 0.0, k3]), "rms_px": rms, "images": [], "rejected": []}


@pytest.mark.parametrize("rms, k3, words", [(2.6, 605.0, ["RMS 2.60 px > 1 px", "k3 = 605 is implausible"]),
                                            (2.6, 0.1, ["RMS 2.60 px"]), (0.3, -50.0, ["k3 = -50"]), (0.3, 0.1, [])])
def test_calibrate_warns_on_a_poor_fit_in_one_line(tmp_path, capsys, monkeypatch, rms, k3, words):
    from hwangmod.annotate import calibrate as cal

    monkeypatch.setattr(cal, "calibrate", lambda *a, **k: _fake_calibration(rms, k3))
    rc, cap = _run(["calibrate", "a.png", "--board", "9x6", "--square", "25", "--out", str(tmp_path / "camera.json")],
                   capsys)
    assert rc == 0 and (tmp_path / "camera.json").exists()
    if not words:
        assert cap.err == ""
        return
    lines = cap.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("hwangmod: warning: poor calibration")
    assert all(w in lines[0] for w in words) and ("k3" in lines[0]) == (abs(k3) > 10)


# ---------------------------------------------------------------- item 5: help and output

def _arguments(parser, path=()):
    """(command path, option or positional name, help) of every argument of every (sub)command."""
    for a in parser._actions:
        if isinstance(a, argparse._SubParsersAction):
            for name, sp in a.choices.items():
                yield from _arguments(sp, (*path, name))
        elif not isinstance(a, (argparse._HelpAction, argparse._VersionAction)):
            yield " ".join(path), (a.option_strings[-1] if a.option_strings else a.dest), a.help


def test_every_option_of_every_command_has_help():
    args = list(_arguments(build_parser()))
    assert len(args) > 150
    missing = {(c, o) for c, o, h in args if not h or h == argparse.SUPPRESS or not h.strip()}
    assert not missing, sorted(missing)
    for cmd, opt in (("train", "--epochs"), ("train", "--batch"), ("train", "--lr"), ("train", "--split"),
                     ("stats", "--split"), ("stats", "--plots"), ("mesh prepare", "--out")):
        assert dict(((c, o), h) for c, o, h in args)[(cmd, opt)]


def test_stats_table_has_a_legend_and_plots_have_whole_number_counts(ds, tmp_path, capsys, monkeypatch):
    import matplotlib.pyplot as plt

    from hwangmod import stats

    rc, cap = _run(["stats", str(ds)], capsys)
    assert rc == 0
    legend = cap.out.strip().splitlines()[-2:]
    assert "hidden, <0.1 ... >=0.9: instances by visib_fract" in legend[0] and "none visible" in legend[0]
    assert "dist p50: median camera distance" in legend[1]
    figs = []
    monkeypatch.setattr(plt, "close", figs.append)
    assert _run(["stats", str(ds), "--plots", str(tmp_path / "p")], capsys)[0] == 0
    (fig,) = figs
    for ax in fig.axes:
        ticks = [t for t in ax.get_yticks() if ax.get_ylim()[0] <= t <= ax.get_ylim()[1]]
        assert ticks and all(float(t).is_integer() for t in ticks), (ax.get_title(), ticks)
        assert ax.get_title()
    for ax in fig.axes[2:]:
        assert 1 <= len(ax.patches) <= 2 * stats.MAX_BARS  # two classes, at most MAX_BARS bars each
    h = stats.Hist(0.0, 10000.0, 5.0)
    h.add(np.linspace(150, 4000, 500))
    edges, (counts,) = stats.histogram_bars([h])
    assert len(edges) <= stats.MAX_BARS and counts.sum() == 500


def test_mesh_citrus_names_the_ripeness_in_words(tmp_path, capsys):
    rc, cap = _run(["mesh", "citrus", str(tmp_path / "u.ply"), "--ripeness", "unripe"], capsys)
    assert rc == 0 and "unripe (ripeness 0)" in cap.out
    assert "faces, ripeness 0.4" in _run(["mesh", "citrus", str(tmp_path / "h.ply"), "--ripeness", "0.4"], capsys)[1].out


# ---------------------------------------------------------------- items 5 and 7: train, predict nothing, eval


def test_train_prints_validation_loss_and_eval_of_nothing_found_says_so(ds, tmp_path, capsys):
    torch = pytest.importorskip("torch")
    torch.set_num_threads(1)
    run = tmp_path / "run"
    rc, cap = _run(["train", str(ds), "--split", SPLIT, "--out", str(run), "--epochs", "1", "--batch", "4",
                    "--val", "0.34", "--long-side", "64"], capsys)
    assert rc == 0, cap.err
    assert "validation loss " in cap.out.splitlines()[-1] and "ETA -" not in cap.err
    csv = tmp_path / "nothing.csv"
    rc, cap = _run(["predict", str(run), str(ds), "--split", SPLIT, "--out", str(csv), "--min-score", "0.9999"],
                   capsys)
    assert rc == 0 and cap.out.startswith("0 detections in 6 images")
    assert "the model found nothing at score >= 0.9999" in cap.err
    for cmd in ("poses", "ripeness"):
        rc, cap = _run(["eval", cmd, str(csv), "--dataset", str(ds), "--split", SPLIT]
                       + (["--no-vsd"] if cmd == "poses" else []), capsys)
        assert rc == 0, cap.err
        assert cap.err.strip() == ("nothing.csv holds no pose estimates: the model found nothing at score >= 0.9999 "
                                   "(predict --min-score); every metric below counts each fruit as missed")
    (tmp_path / "nothing.csv.json").unlink()  # results from elsewhere: no threshold to name
    rc, cap = _run(["eval", "ripeness", str(csv), "--dataset", str(ds), "--split", SPLIT], capsys)
    assert rc == 0 and "the method found nothing" in cap.err


# ---------------------------------------------------------------- item 6: the README Quick start


INPUT_FLAGS = ("--images", "--camera", "--dataset", "--source")


def _quick_start():
    text = (REPO / "README.md").read_text()
    block = text.split("## Quick start\n\n```\n", 1)[1].split("```", 1)[0]
    out = []
    for line in block.strip().splitlines():
        cmd, _, comment = line.partition("  #")
        out.append((shlex.split(cmd.replace(".venv/bin/hwangmod ", "", 1)), comment.strip()))
    return out


def test_quick_start_inputs_come_from_make_demo_an_earlier_line_or_say_where():
    made = {"out/demo"}  # make demo renders jobs/demo.toml there
    ap = build_parser()
    for argv, comment in _quick_start():
        args = ap.parse_args(argv)
        ins = [a for prev, a in zip(argv, argv[1:]) if not a.startswith("-")
               and (not prev.startswith("-") or prev in INPUT_FLAGS) and ("/" in a or "." in a or a in ("real", "photos"))]
        outs = {getattr(args, k) for k in ("out", "output") if isinstance(getattr(args, k, None), str)}
        if argv[0] in ("merge", "mix"):
            outs.add(argv[1])
        for a in ins:
            if a in outs or a.split(":")[0] in outs:
                continue
            root = a.split(":")[0].split("/*")[0]
            known = (REPO / root).exists() or any(root == m or root.startswith(m + "/") for m in made)
            assert known or root.split("/")[0] in comment or root in comment, (argv, a)
        made |= {str(o) for o in outs} | ({str(Path(args.out).parent)} if getattr(args, "out", None) else set())
    assert "installs hwangmod[all]" in (REPO / "README.md").read_text()


@pytest.mark.parametrize("p0, p1", [((300, 100), (330, 130)), ((-10, 5), (20, 40)), ((310, 230), (330, 250)),
                                    ((5, 23), (30, 60))])
def test_a_tracking_frames_id_label_stays_inside_the_image(p0, p1):
    from hwangmod.track.run import BANNER_PX, label_origin

    W, H, tw, th = 320, 240, 40, 10
    x, y = label_origin(p0, p1, tw, th, W, H)
    assert 0 <= x and x + tw < W and BANNER_PX <= y - th and y < H
