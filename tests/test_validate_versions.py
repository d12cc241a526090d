"""validate warns (one line) when a dataset's scenes were made with different library versions (issue 25:
each rendered scene's scene_spec.json records them in ``made_with``)."""

import json

from conftest import write_job
from hwangmod.bop.provenance import versions_differ
from hwangmod.cli import main
from hwangmod.farm import bookkeeping
from hwangmod.farm.runner import render_job
from hwangmod.validate import validate_dataset


def test_versions_differ_has_one_home_shared_with_the_farm():
    recs = [{"versions": {"numpy": "1.26.4", "bpy": "5.0.1"}}, None, {"versions": {"numpy": "1.26.3", "bpy": "5.0.1"}},
            {"seed": 3}, {"versions": {"opencv": "4.11"}}]
    assert bookkeeping.versions_differ is versions_differ
    assert versions_differ(recs) == {"numpy": ["1.26.3", "1.26.4"]}
    assert versions_differ([recs[0], recs[0]]) == {}


def test_scenes_made_with_other_versions_give_one_warning(tmp_path, capsys):
    job = write_job(tmp_path, "v", scenes=3, views=1, width=96, height=72, extra='engine = "raster"\n')
    render_job(job, progress=False)
    ds = tmp_path / "out-v"
    assert validate_dataset(ds).findings == []
    spec = ds / "train_pbr/000002/scene_spec.json"
    d = json.loads(spec.read_text())
    pkg = sorted(d["made_with"]["versions"])[0]
    mine = d["made_with"]["versions"][pkg]
    d["made_with"]["versions"][pkg] = "0.0.1"
    spec.write_text(json.dumps(d))
    rc = main(["validate", str(ds)])
    lines = capsys.readouterr().out.strip().splitlines()
    assert rc == 0
    warn = [line for line in lines if line.startswith("warning")]
    assert len(warn) == 1 and len(lines) == 2, lines
    assert "train_pbr/000002" in warn[0] and "different library versions" in warn[0]
    assert f"{pkg} {', '.join(sorted(['0.0.1', mine]))}" in warn[0] and "1 of 3 scenes" in warn[0]
