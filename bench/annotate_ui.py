"""Latency of ``hwangmod annotate ui``'s JSON API over real HTTP (the page waits on these).

The workspace is the browser test's (tests/test_annotate_ui.py): a 640x480 raster photo of obj 1 through a
distorted camera. Each request is timed RUNS times, client side (urllib, one connection per request):
images list, solve (8 pairs, with the overlay), a model view of 384 px at a new angle (not cached) and
the half-size view the page asks for while the model is being turned, a pick
in the last view (cached), a save (re-saving the same photo: the whole scene is rewritten).
Run: .venv/bin/python bench/annotate_ui.py
"""

from __future__ import annotations

import sys
import tempfile
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from test_annotate_ui import MODELS, Client, body, front_points, make_workspace, photo_pixels  # noqa: E402

from _common import report, spread  # noqa: E402
from hwangmod.annotate.session import LabelSession  # noqa: E402
from hwangmod.annotate.ui import UIServer  # noqa: E402

RUNS = 7


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        ws = make_workspace(Path(tmp))
        server = UIServer(LabelSession(Path(tmp) / "real", "train_real", ws["photos"], ws["camera"], MODELS), "127.0.0.1", 0)
        th = threading.Thread(target=server.serve_forever, daemon=True)
        th.start()
        c = Client(server.url)
        X = front_points(ws["mesh"], ws["R"], ws["t"], 8)
        b = body(X, photo_pixels(X, ws["R"], ws["t"]))
        assert c.json("POST", "/api/save", b)[0] == 200  # warm: models loaded, dataset created
        requests = {
            "GET /api/images": lambda k: c.json("GET", "/api/images"),
            "POST /api/solve (8 pairs)": lambda k: c.json("POST", "/api/solve", b),
            "GET /api/model (384 px, new view)": lambda k: c.json("GET", f"/api/model/1?yaw={10 + 7 * k}&size=384"),
            "GET /api/model (192 px, while turning)": lambda k: c.json("GET", f"/api/model/1?yaw={11 + 7 * k}&size=192"),
            "POST /api/pick (cached view)": lambda k: c.json("POST", "/api/pick", {"obj_id": 1, "view": {"yaw": 10 + 7 * (RUNS - 1), "size": 384}, "pixel": [192, 192]}),
            "POST /api/save (re-save)": lambda k: c.json("POST", "/api/save", b),
        }
        rows, raw = [], {}
        for name, fn in requests.items():
            ms = []
            for k in range(RUNS):
                t0 = time.perf_counter()
                code, _ = fn(k)
                ms.append((time.perf_counter() - t0) * 1e3)
                assert code == 200, name
            s = spread(ms)
            raw[name] = ms
            rows.append({"request": name, "runs": s["runs"], "min ms": s["min"], "median ms": s["median"], "max ms": s["max"]})
        server.shutdown()
        server.server_close()
    report("annotate_ui", rows, {"runs_ms": raw})


if __name__ == "__main__":
    main()
