"""``hwangmod stats DATASET --against REAL`` (issue 28 item 3): the domain-gap report.

The "real" side is the fixture's own rendered images exported with ``hwangmod export coco`` (and ``export
yolo``): against itself every distance is 0; darkened by a known factor, brightness, value and sharpness move
by what arithmetic predicts (numpy on the decoded images, not the report's code), while counts and boxes do
not move. The per-image measures are checked against constructed images with known answers (noise of known
σ, the Laplacian variance of white noise, a painted sky, a flat-coloured fruit), and bad input is one line.
"""

import json
import shutil

import cv2
import numpy as np
import pytest

from conftest import write_job
from hwangmod.cli import main
from hwangmod.core.errors import HwangmodError
from hwangmod.farm.runner import render_job
from hwangmod.stats import cli as stats_cli
from hwangmod.stats import gap, sources
from hwangmod.stats import measure as ms

SPLIT = "train_pbr"


@pytest.fixture(scope="module")
def ds(tmp_path_factory):
    d = tmp_path_factory.mktemp("gap")
    job = write_job(d, "gap", scenes=2, views=2, width=160, height=120, scene="orchard_young", extra='engine = "raster"\n')
    render_job(job, progress=False)
    return d / "out-gap"


@pytest.fixture(scope="module")
def coco(ds, tmp_path_factory):
    out = tmp_path_factory.mktemp("real") / "coco"
    assert main(["export", "coco", str(ds), str(out), "--seg", "rle"]) == 0
    return out


def _lines(capsys):
    cap = capsys.readouterr()
    return cap.out, [ln for ln in cap.err.splitlines() if ln.strip()]


def test_against_itself_every_distance_is_zero(ds, coco, tmp_path, capsys):
    assert main(["stats", str(ds), "--against", str(coco), "--out", str(tmp_path / "r")]) == 0
    out, err = _lines(capsys)
    rep = json.loads((tmp_path / "r" / "domain_gap.json").read_text())
    assert (tmp_path / "r" / "domain_gap.png").stat().st_size > 20_000
    assert set(rep["statistics"]) == set(gap.STATISTICS)
    assert rep["synthetic"]["images"] == rep["real"]["images"] == 4 and rep["real"]["labels"] == "COCO"
    assert rep["synthetic"]["fruit"] == rep["real"]["fruit"] > 10
    assert rep["real"]["fruit_colour_from"] == {"masks": rep["real"]["fruit"]}  # RLE masks used
    for key, st in rep["statistics"].items():
        assert st["wasserstein"] == pytest.approx(0.0, abs=1e-9), key
        assert st["synthetic"] == st["real"], key
    for key in gap.STATISTICS:  # one row per statistic in the printed table
        assert any(line.startswith(key + " ") for line in out.splitlines()), key
    assert err[-1].endswith("domain_gap.png") and not rep["notes"]


def test_yolo_export_of_the_same_images_is_the_same_data(ds, tmp_path, capsys):
    real = tmp_path / "yolo"
    assert main(["export", "yolo", str(ds), str(real), "--task", "segment", "--min-visib", "0"]) == 0
    rep = gap.domain_gap(ds, real)
    st = rep["statistics"]
    assert rep["real"]["labels"] == "YOLO" and rep["real"]["images"] == 4
    assert st["fruit_per_image"]["wasserstein"] == 0.0  # every visible fruit, background images included
    assert st["box_size"]["wasserstein"] < 0.005  # boxes of the rasterised polygons: within a pixel
    for key in ("brightness", "sky_fraction", "sharpness", "noise"):  # the very same pixels
        assert st[key]["wasserstein"] == pytest.approx(0.0, abs=1e-9), key
    # polygons (one ring, rasterised as Ultralytics does) are close to the masks, not equal
    assert st["fruit_hue"]["wasserstein"] < 2 and st["nonfruit_value"]["wasserstein"] < 1


def test_darkened_images_shift_brightness_by_the_expected_amount(ds, coco, tmp_path):
    f = 0.5
    dark = tmp_path / "dark"
    shutil.copytree(coco, dark)
    js = dark / "annotations" / f"instances_{SPLIT}.json"
    doc = json.loads(js.read_text())
    grey = []
    for im in doc["images"]:
        p = dark / SPLIT / im["file_name"]
        bgr = cv2.imread(str(p))
        p.unlink()
        grey.append(bgr[..., ::-1].astype(float) @ [0.299, 0.587, 0.114])  # ITU-R 601 luma, independent of cv2
        im["file_name"] = p.with_suffix(".png").name
        cv2.imwrite(str(p.with_suffix(".png")), np.round(bgr * f).astype(np.uint8))
    js.write_text(json.dumps(doc))
    st = gap.domain_gap(ds, dark)["statistics"]
    # a monotone map v -> f v moves every value by (1 - f) v: W1 = (1 - f) · mean (rounding: < 0.5 level)
    assert st["brightness"]["wasserstein"] == pytest.approx((1 - f) * np.concatenate(grey).mean(), abs=0.5)
    for key in ("nonfruit_value", "fruit_value"):
        assert st[key]["wasserstein"] == pytest.approx((1 - f) * st[key]["synthetic"]["mean"], abs=0.75), key
        assert st[key]["median_shift"] > 0  # the synthetic side is the brighter one
    assert st["sharpness"]["wasserstein"] == pytest.approx(np.log10(1 / f**2), abs=0.03)  # var scales by f²
    assert st["noise"]["wasserstein"] == pytest.approx((1 - f) * st["noise"]["synthetic"]["mean"], rel=0.1)
    assert st["fruit_per_image"]["wasserstein"] == 0 and st["box_size"]["wasserstein"] == 0
    assert st["fruit_hue"]["wasserstein"] < 1 and st["sky_fraction"]["real"]["mean"] < st["sky_fraction"]["synthetic"]["mean"]


def test_noise_estimate_recovers_a_known_sigma():
    rng = np.random.default_rng(0)
    yy, xx = np.mgrid[0:240, 0:320]
    smooth = 60 + 0.3 * xx + 0.2 * yy + 20 * np.sin(xx / 40.0)  # ramps and a slow wave: not noise
    for sigma in (2.0, 5.0):
        assert ms.noise_sigma(smooth + rng.normal(0, sigma, smooth.shape)) == pytest.approx(sigma, rel=0.05)
    assert ms.noise_sigma(smooth) < 0.05


def test_sharpness_is_the_laplacian_variance_of_white_noise():
    """For i.i.d. noise of σ the 4-neighbour Laplacian (1+1+1+1+16 = 20 squared weights) has variance 20 σ²."""
    img = np.random.default_rng(1).normal(128, 6.0, (300, 300)).astype(np.float32)
    assert ms.sharpness(img) == pytest.approx(np.log10(20 * 36), abs=0.02)
    blurred = cv2.GaussianBlur(img, (0, 0), 2.0)
    assert ms.sharpness(blurred) < ms.sharpness(img) - 1


def _rgb_image(rows):
    """A 100 × 80 BGR image from (row count, RGB colour) bands, top to bottom."""
    bands = [np.tile(np.array(c[::-1], np.uint8), (n, 80, 1)) for n, c in rows]
    return np.concatenate(bands)


def test_sky_fraction_counts_blue_and_overcast_pixels_of_the_upper_half():
    sky, overcast, leaves, fruit = (135, 206, 235), (222, 222, 228), (60, 110, 40), (230, 120, 20)
    img = _rgb_image([(30, sky), (10, overcast), (10, leaves), (50, sky)])  # sky in the lower half is not counted
    assert ms.sky_fraction(cv2.cvtColor(img, cv2.COLOR_BGR2HSV)) == pytest.approx(40 / 50)
    for c in (leaves, fruit, (40, 60, 140)):  # foliage, fruit and a dark blue are not sky
        assert ms.sky_fraction(cv2.cvtColor(_rgb_image([(100, c)]), cv2.COLOR_BGR2HSV)) == 0.0


def test_fruit_colour_from_box_centres_and_masks():
    leaves, fruit = (60, 110, 40), (230, 120, 20)
    img = _rgb_image([(100, leaves)])
    cv2.circle(img, (40, 50), 20, fruit[::-1], -1)
    box = np.array([[20, 30, 61, 71]], float)  # the disc's pixel-edge box
    want = cv2.cvtColor(np.array([[fruit[::-1]]], np.uint8), cv2.COLOR_BGR2HSV)[0, 0]
    leaf = cv2.cvtColor(np.array([[leaves[::-1]]], np.uint8), cv2.COLOR_BGR2HSV)[0, 0]
    disc = np.all(img == fruit[::-1], axis=2)
    for masks, pixels in ((None, "masks"), ([disc], "masks"), ([disc], "boxes")):
        m = ms.measure_image(img, box, masks, pixels)
        assert m.fruit == 1 and m.fruit_from == ("masks" if masks is not None and pixels == "masks" else "box centres")
        assert np.array_equal(m.fruit_hsv[0], want)  # the centre patch lies inside the disc
        assert np.flatnonzero(m.nonfruit[2]).tolist() == [leaf[2]]  # non-fruit: leaves only
    assert m.box_rel[0] == pytest.approx(np.sqrt(41 * 41 / (80 * 100)))
    assert ms.unwrap_hue(np.array([178, 2, 149, 150])).tolist() == [-2, 2, 149, -30]
    assert ms.box_pixels([0, 0, 1, 1], 10, 10) == (slice(0, 1), slice(0, 1))


def test_work_size_scales_large_images_down():
    img = np.random.default_rng(2).integers(0, 255, (960, 1280, 3), np.uint8)
    m = ms.measure_image(img, np.array([[100, 100, 300, 200]], float), None, work_size=640)
    assert m.size == (1280, 960) and m.work_size == (640, 480)
    assert m.box_rel[0] == pytest.approx(np.sqrt(200 * 100 / (1280 * 960)))
    assert gap.pick(list(range(10)), 4) == [0, 3, 6, 9] and gap.pick([1, 2], 0) == [1, 2]
    assert stats_cli.DEFAULT_WORK_SIZE == ms.DEFAULT_WORK_SIZE and stats_cli.DEFAULT_MAX_IMAGES == gap.DEFAULT_MAX_IMAGES


def _bad_coco_box(coco, tmp_path):
    real = tmp_path / "badbox"
    shutil.copytree(coco, real)
    js = real / "annotations" / f"instances_{SPLIT}.json"
    doc = json.loads(js.read_text())
    doc["annotations"][0]["bbox"] = [150.0, 10.0, 30.0, 10.0]  # x2 = 180 on a 160 px wide image
    js.write_text(json.dumps(doc))
    return real


def _not_json(coco, tmp_path):
    real = tmp_path / "notjson"
    real.mkdir()
    (real / "instances_x.json").write_text("{'images': [")
    return real


def _image_missing(coco, tmp_path):
    real = tmp_path / "missing"
    shutil.copytree(coco, real)
    sorted((real / SPLIT).iterdir())[0].unlink()
    return real


def _labels_only(coco, tmp_path):
    lab = tmp_path / "yololess" / "labels" / "train"
    lab.mkdir(parents=True)
    (lab / "a.txt").write_text("0 0.5 0.5 0.1 0.1\n")
    return tmp_path / "yololess"


@pytest.mark.parametrize("make, text", [
    (lambda coco, tmp: tmp / "nowhere", "nowhere: real-image folder not found"),
    (_not_json, "instances_x.json: not a COCO json file: not JSON"),
    (_bad_coco_box, "lies outside the 160×120 image"),
    (_labels_only, "a.txt: a YOLO label file without its image"),
    (_image_missing, f"instances_{SPLIT}.json: image 'train_pbr_000000_000000.jpg' (id 1) not found in"),
])
def test_bad_real_input_is_one_line_exit_2(ds, coco, tmp_path, capsys, make, text):
    real = make(coco, tmp_path)
    assert main(["stats", str(ds), "--against", str(real), "--out", str(tmp_path / "o")]) == 2
    out, err = _lines(capsys)
    assert len(err) == 1 and text in err[0], err
    assert not (tmp_path / "o").exists()


def test_against_needs_out_and_yolo_boxes_outside_are_refused(ds, tmp_path, capsys):
    assert main(["stats", str(ds), "--against", str(tmp_path)]) == 2
    assert "--against needs --out" in _lines(capsys)[1][0]
    real = tmp_path / "y"
    real.mkdir()
    cv2.imwrite(str(real / "a.png"), np.zeros((20, 30, 3), np.uint8))
    (real / "a.txt").write_text("0 0.9 0.5 0.4 0.2\n")
    assert main(["stats", str(ds), "--against", str(real), "--out", str(tmp_path / "o")]) == 2
    (line,) = _lines(capsys)[1]
    assert "a.txt: line 1: box" in line and "normalised to [0, 1]" in line
    (real / "a.txt").write_text("0 0.5 0.5 0.4 0.2\n")
    (real / "meta.json").write_text('{"camera": "D435"}')  # JSON, not COCO: passed over
    recs, kind = sources.real_images(real)
    boxes, masks = recs[0].labels(30, 20)
    assert kind == "YOLO" and masks is None and np.allclose(boxes, [[9, 8, 21, 12]])  # (0.3..0.7)·30, (0.4..0.6)·20
    (real / "a.txt").unlink()
    (real / "a.png").unlink()
    with pytest.raises(HwangmodError, match='meta.json: not a COCO instances file'):
        sources.real_images(real)
