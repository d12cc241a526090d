"""Cultivar sizes (issue 28 item 1): ``[fruit] cultivar`` / ``size_mm`` draw each fruit's model among the
size variants whose diameter lies in the range; measured on the rendered dataset (raster engine): every
ground-truth pose is a rotation (no scale) and its model's diameter, measured on the PLY, is in range."""

import numpy as np
import pytest

from conftest import REPO, write_job
from hwangmod.bop import jsonio, layout
from hwangmod.bop.ply import read_ply_strict
from hwangmod.cli import main
from hwangmod.farm.runner import render_job
from hwangmod.scene.fruit import CULTIVAR_SIZES_MM

SIZES = REPO / "meshes" / "sizes" / "models"
PRESET = "orchard_young"  # the cheap orchard preset: the sapling


def _job(tmp_path, fruit_lines: str, name="cv"):
    text = (REPO / "scenes" / f"{PRESET}.toml").read_text().replace("[fruit]\n", "[fruit]\n" + fruit_lines)
    (tmp_path / "cultivar.toml").write_text(text)
    p = write_job(tmp_path, name, scenes=1, views=1, width=64, height=48, scene=PRESET, extra='engine = "raster"\n')
    p.write_text(p.read_text().replace(str(REPO / "scenes" / f"{PRESET}.toml"), str(tmp_path / "cultivar.toml"))
                 .replace(str(REPO / "meshes" / "models"), str(SIZES)))
    return p


def _diameters():
    """Equatorial diameter (mm) of each size-variant model: the widest horizontal chord of its vertices
    over 90 directions (the stem axis is +Z), measured here on the PLY."""
    out = {}
    for o in range(1, 7):
        v = read_ply_strict(SIZES / f"obj_{o:06d}.ply", toolkit_types=False).vertices
        a = np.linspace(0, np.pi, 90, endpoint=False)
        proj = v[:, :2] @ np.stack([np.cos(a), np.sin(a)])
        out[o] = float((proj.max(0) - proj.min(0)).max())
    return out


@pytest.mark.parametrize("lines,rng", [('cultivar = "orange"\n', CULTIVAR_SIZES_MM["orange"]),
                                        ('cultivar = "mandarin"\n', CULTIVAR_SIZES_MM["mandarin"]),
                                        ("size_mm = [55.0, 60.0]\n", (55.0, 60.0))],
                         ids=["orange", "mandarin", "size_mm"])
def test_placed_fruit_sizes_lie_in_the_cultivar_range(tmp_path, lines, rng):
    render_job(_job(tmp_path, lines), progress=False)
    diam = _diameters()
    placed = []
    for sd in sorted(d for d in (tmp_path / "out-cv" / "train_pbr").iterdir() if layout.SCENE_DIR_RE.match(d.name)):
        for anns in jsonio.load_scene_gt(sd / layout.SCENE_GT).values():
            for a in anns:
                R = np.asarray(a["cam_R_m2c"]).reshape(3, 3)
                assert abs(np.linalg.det(R) - 1) < 1e-6  # a pose carries no scale: the size is the model's
                placed.append(a["obj_id"])
    assert placed
    lo, hi = rng
    assert all(lo - 0.5 <= diam[o] <= hi + 0.5 for o in placed)  # the widest chord, within its 90-step error
    assert len(set(placed)) < 6  # the range leaves some size variants out


def test_a_range_without_models_is_one_line(tmp_path, capsys):
    p = _job(tmp_path, "size_mm = [100.0, 120.0]\n", "bad")
    assert main(["render", str(p), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "fruit.size_mm" in err and "100-120 mm" in err
