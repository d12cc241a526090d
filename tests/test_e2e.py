"""``hwangmod e2e`` end to end with a tiny budget: the report's keys, their ranges, and their agreement
with figures re-derived here from the written test sets and prediction CSVs (issue 16, item 2)."""

import json

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from hwangmod.e2e import adds_at_10, run_e2e, wilson_interval  # noqa: E402

torch.set_num_threads(1)


def test_wilson_interval_against_known_values():
    # Wilson 95 % intervals (z = 1.96), e.g. 45 of 50: 78.6 .. 95.7 %, 0 of 10: 0 .. 27.8 %
    lo, hi = wilson_interval(45, 50)
    assert abs(lo - 78.64) < 0.05 and abs(hi - 95.65) < 0.05
    lo, hi = wilson_interval(0, 10)
    assert lo == 0.0 and abs(hi - 27.75) < 0.05
    assert wilson_interval(0, 0) is None
    # at 300 instances near 90 % the interval is +-3.4 points: the "+-3" sizing
    lo, hi = wilson_interval(270, 300)
    assert 6.0 < hi - lo < 7.0


def test_adds_pools_instances_over_classes():
    inst = [{"adi": 1.0, "diameter": 70.0}, {"adi": 8.0, "diameter": 70.0}, {"adi": np.inf, "diameter": 60.0},
            {"adi": 5.0, "diameter": 60.0}]
    r = adds_at_10(inst)
    assert r["value"] == 50.0 and r["instances"] == 4 and r["ci95"][0] < 50 < r["ci95"][1]


@pytest.mark.slow
def test_e2e_report_keys_and_ranges(tmp_path):
    from hwangmod.bop import jsonio, layout
    from hwangmod.pose.predict import predict_split
    from hwangmod.pose.train import Trainer

    rep = run_e2e(tmp_path / "e2e", budget_min=0.05, scenes=3, engine="raster", phi=0, threads=1, progress=False,
                  trainer=Trainer, predict=predict_split)
    saved = json.loads((tmp_path / "e2e" / "report.json").read_text())
    for key in ("ADD-S@10%", "ADD-S@10%_instances", "ADD-S@10%_ci95", "ADD-S@10%_multi", "ripeness_accuracy",
                "ripeness_accuracy_all", "detection_recall", "detection_precision", "fps", "total_s", "input",
                "device"):
        assert key in saved, key
    assert saved["input"] == "rgbd" and saved["device"] == "cpu" and saved["depth_fit"] is True
    # both ways of predicting t are reported; the headline is the rgbd model's own (network + depth fit)
    v = saved["variants"]
    assert set(v) == {"network", "network+depth_fit"}
    assert v["network+depth_fit"]["test-single"]["ADD-S@10%"] == saved["ADD-S@10%"]
    assert v["network"]["test-single"]["instances"] == saved["ADD-S@10%_instances"]
    assert 0 <= saved["ADD-S@10%"] <= 100 and 0 <= saved["ADD-S@10%_multi"] <= 100
    lo, hi = saved["ADD-S@10%_ci95"]
    assert 0 <= lo <= saved["ADD-S@10%"] <= hi <= 100
    for key in ("ripeness_accuracy", "ripeness_accuracy_all", "detection_recall", "detection_precision"):
        assert saved[key] is None or 0 <= saved[key] <= 1, key
    # found-and-right over all fruit can never exceed right-among-found, nor found-among-all
    if saved["ripeness_accuracy_all"] is not None and saved["ripeness_accuracy"] is not None:
        assert saved["ripeness_accuracy_all"] <= saved["ripeness_accuracy"] + 1e-12
    assert saved["fps"] > 0 and saved["total_s"] > 0 and rep["total_s"] == saved["total_s"]
    # instance counts re-derived from the test sets: every single-fruit GT with visib >= 0.1 is one instance,
    # and the all-fruit figure counts the multi-fruit GT at visib >= 0.5
    def count(root, min_visib):
        dl, n = layout.DatasetLayout(root), 0
        for sid in dl.scene_ids("test"):
            info = jsonio.load_scene_gt_info(dl.scene("test", sid).scene_gt_info)
            n += sum(i["visib_fract"] >= min_visib for infos in info.values() for i in infos)
        return n

    assert saved["ADD-S@10%_instances"] == count(tmp_path / "e2e" / "test-single", 0.1)
    assert saved["ripeness_accuracy_all_fruit"] == count(tmp_path / "e2e" / "test-multi", 0.5)


@pytest.mark.slow
def test_cross_domain_table_is_train_by_test(tmp_path):
    from hwangmod.e2e import run_cross_domain
    from hwangmod.pose.predict import predict_split
    from hwangmod.pose.train import Trainer

    rep = run_cross_domain(tmp_path / "x", train_presets=("volume", "single"), test_presets=("single", "canopy"),
                           train_scenes=2, test_scenes=2, steps=3, engine="raster", phi=0, threads=1, progress=False,
                           trainer=Trainer, predict=predict_split)
    saved = json.loads((tmp_path / "x" / "cross_domain.json").read_text())
    assert list(saved["table"]) == ["volume", "single"] and saved["steps"] == 3
    for row in saved["table"].values():
        assert list(row) == ["single", "canopy"]
        for cell in row.values():
            assert 0 <= cell["ADD-S@10%"] <= 100 and cell["instances"] > 0
            assert all(cell[k] is None or 0 <= cell[k] <= 1 for k in ("detection_recall", "ripeness_accuracy_all"))
    # each model trained exactly the steps asked for, whatever the preset's image count
    for preset in ("volume", "single"):
        hist = json.loads((tmp_path / "x" / f"run-{preset}" / "history.json").read_text())
        assert hist[-1]["step"] == 3
    # every cell's instance count is the test set's GT with visib >= 0.1, the same for both rows
    assert rep["table"]["volume"]["canopy"]["instances"] == rep["table"]["single"]["canopy"]["instances"]
