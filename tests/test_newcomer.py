"""Issue 30, what a newcomer trips over: a DataLoader collate for varying fruit counts, no foreign noise
on the terminal, checks up front, help text for every flag, readable output, a Quick start that runs."""

from __future__ import annotations

import pytest

from conftest import write_job
from hwangmod.cli import main
from hwangmod.data import BopDataset
from hwangmod.farm.runner import render_job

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
    from hwangmod.data import collate
    from hwangmod.errors import HwangmodError
    from hwangmod.shards import ShardDataset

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
