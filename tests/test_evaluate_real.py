"""``--real-test`` metrics on a fixture of rendered images exported as COCO: detections that are the GT
boxes score recall = precision = AP50 = 1; boxes shifted off their fruit score 0; half of them score what
counting says; pycocotools' AP50 agrees with a hand-computed precision-recall curve."""

import json

import numpy as np
import pytest

from conftest import write_job
from hwangmod.core.errors import HwangmodError
from hwangmod.evaluate.real import ap50, contact_sheet, evaluate_photos, load_photos
from hwangmod.export.coco import export_coco
from hwangmod.farm.runner import render_job


@pytest.fixture(scope="module")
def real(tmp_path_factory):
    d = tmp_path_factory.mktemp("real")
    job = write_job(d, "re", scenes=3, views=2, width=160, height=120, extra='engine = "raster"\n')
    job.write_text(job.read_text().replace("[job]\n", '[job]\nsplit = "test"\n'))
    render_job(job, progress=False)
    export_coco(d / "out-re", d / "coco")
    return d / "coco"


def gt_dets(photos, shift=0.0, keep=lambda k: True):
    """Detections equal to the non-crowd GT boxes (hwangmod's convention: x2 = x + w - 1), shifted by
    ``shift`` box widths; class ripe (obj 1), scores falling with the box index."""
    out, k = [], 0
    for p in photos:
        ds = []
        for b, crowd in zip(p.boxes, p.crowd):
            if crowd:
                continue
            x, y, w, h = b
            if keep(k):
                ds.append((1, 0.9 - 0.001 * k, np.array([x + shift * w, y, x + shift * w + w - 1, y + h - 1])))
            k += 1
        out.append(ds)
    return out


def test_gt_boxes_score_perfectly_and_shifted_ones_not(real, tmp_path):
    photos = load_photos(real)
    n_gt = sum(int((~p.crowd).sum()) for p in photos)
    assert len(photos) == 6 and n_gt >= 6
    r = evaluate_photos(photos, gt_dets(photos))
    assert r["recall"] == 1.0 and r["precision"] == 1.0 and r["AP50"] == pytest.approx(1.0)
    assert r["gt_boxes"] == n_gt and r["predicted_classes"] == {"ripe": n_gt}
    # shifted by 0.4 of their width: IoU = 0.6 / 1.4 = 0.43 < 0.5 -> nothing matches
    r = evaluate_photos(photos, gt_dets(photos, shift=0.4))
    assert r["recall"] == 0.0 and r["precision"] == 0.0 and r["AP50"] == 0.0
    # shifted by 0.2: IoU = 0.8 / 1.2 = 0.67 -> all match
    assert evaluate_photos(photos, gt_dets(photos, shift=0.2))["recall"] == 1.0
    # every other box found: recall 1/2 (rounded up), precision 1; AP50 = recall reached at precision 1
    half = evaluate_photos(photos, gt_dets(photos, keep=lambda k: k % 2 == 0))
    found = (n_gt + 1) // 2
    assert half["matched"] == found and half["recall"] == pytest.approx(found / n_gt) and half["precision"] == 1.0
    # COCO's 101-point interpolation: precision 1 at recall points <= found / n_gt, 0 beyond
    expect = np.mean(np.linspace(0, 1, 101) <= found / n_gt + 1e-12)
    assert half["AP50"] == pytest.approx(expect, abs=1e-9)
    assert ap50(photos, [[] for _ in photos]) == 0.0
    sheet = contact_sheet(photos, gt_dets(photos), tmp_path / "sheet.png")
    import cv2

    im = cv2.imread(str(sheet))
    assert im.shape[1] == 4 * 240 and im.shape[0] == 18 + 2 * 180  # 6 photos: 2 rows of 4 tiles (160x120 -> 240x180)


def test_bad_real_test_folders_are_one_line(real, tmp_path):
    with pytest.raises(HwangmodError, match="folder not found"):
        load_photos(tmp_path / "none")
    (tmp_path / "empty").mkdir()
    with pytest.raises(HwangmodError, match="exactly one COCO instances file"):
        load_photos(tmp_path / "empty")
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "a.json").write_text(json.dumps({"images": [{"id": 1}], "annotations": []}))
    with pytest.raises(HwangmodError, match="not a COCO instances file"):
        load_photos(bad)
    gone = tmp_path / "gone"
    gone.mkdir()
    doc = json.loads(next((real / "annotations").glob("*.json")).read_text())
    (gone / "x.json").write_text(json.dumps(doc))
    with pytest.raises(HwangmodError, match="photo\\(s\\) of the COCO file are missing"):
        load_photos(gone)
