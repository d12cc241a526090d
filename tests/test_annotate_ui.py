"""``hwangmod annotate ui``: the JSON API over real HTTP (every refusal, the server surviving bad
requests, saves equal to ``annotate add``'s), the model pane's picking against an independent ray cast,
and the page itself in headless Chromium (clicks -> pose within 1 mm / 1 deg -> save -> validate clean).

The photo is a raster render of obj 1 at a known pose through a camera with known intrinsics and
distortion (the render is warped through the distortion), so the ground truth is geometry: a model point
X appears at the pixel cv2.projectPoints(X; R, t, K, dist) gives.
"""

from __future__ import annotations

import json
import os
import shutil
import threading
import urllib.error
import urllib.request
from pathlib import Path

import cv2
import numpy as np
import pytest

from conftest import REPO
from hwangmod.annotate.label import add_image, dump_points
from hwangmod.annotate.modelview import View, shade
from hwangmod.annotate.session import LabelSession
from hwangmod.annotate.ui import UIServer
from hwangmod.bop import images, jsonio
from hwangmod.bop.ply import read_ply_strict, vertex_normals
from hwangmod.core.geometry import rot_about, rotation_angle_deg
from hwangmod.validate import validate_dataset

MODELS = REPO / "meshes" / "models"
W, H = 640, 480
K = np.array([[615.0, 0, 322.0], [0, 612.0, 237.0], [0, 0, 1]])
DIST = np.array([-0.08, 0.03, 0.0005, -0.0003, 0.0])
PHOTO = "fruit_0001.png"


def _truth():
    """The photo's pose: about the model pane's default view (so its front faces the camera), tilted."""
    info = jsonio.load_models_info(MODELS / "models_info.json")[1]
    _, Rv, _ = View.parse({}).camera(info)
    R = rot_about([0.3, 1.0, 0.2], np.radians(6.0)) @ Rv
    return R, np.array([14.0, -9.0, 240.0])


def _distort(uv):
    """Undistorted-image pixels -> original-photo pixels (the camera's distortion)."""
    xy = (np.asarray(uv, float) - K[:2, 2]) / [K[0, 0], K[1, 1]]
    p, _ = cv2.projectPoints(np.hstack([xy, np.ones((len(xy), 1))]), np.zeros(3), np.zeros(3), K, DIST)
    return p.reshape(-1, 2)


def photo_pixels(X, R, t):
    """Where model points X (mm) appear in the (distorted) photo: OpenCV's projection, not hwangmod's."""
    p, _ = cv2.projectPoints(np.asarray(X, float), cv2.Rodrigues(R)[0], t, K, DIST)
    return p.reshape(-1, 2)


def make_workspace(root: Path) -> dict:
    """photos/ (one rendered fruit photo + a blank one), cam/camera.json + camera_calibration.json."""
    R, t = _truth()
    mesh = read_ply_strict(MODELS / "obj_000001.ply")
    rng = np.random.default_rng(0)
    bg = np.clip(rng.normal([70, 95, 60], 12, (H, W, 3)), 0, 255).astype(np.uint8)
    und, depth = shade(K, W, H, R, t, mesh)
    und = np.where(depth[..., None] > 0, und, bg)
    uu, vv = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    src = cv2.undistortPoints(np.stack([uu.ravel(), vv.ravel()], 1).reshape(-1, 1, 2), K, DIST, P=K).reshape(H, W, 2)
    photo = cv2.remap(und, src[..., 0].astype(np.float32), src[..., 1].astype(np.float32), cv2.INTER_LINEAR)
    (root / "photos").mkdir(parents=True)
    images.save_rgb(root / "photos" / PHOTO, photo)
    images.save_rgb(root / "photos" / "fruit_0002.png", bg)
    (root / "photos" / "notes.txt").write_text("not an image")
    (root / "cam").mkdir()
    jsonio.save_camera(root / "cam" / "camera.json", W, H, K, 1.0)
    (root / "cam" / "camera_calibration.json").write_text(json.dumps({"K": K.tolist(), "dist": DIST.tolist()}))
    (root / "secret.txt").write_text("outside the served folders")
    return {"R": R, "t": t, "mesh": mesh, "photos": root / "photos", "camera": root / "cam" / "camera.json"}


def front_points(mesh, R, t, n, seed=1):
    """``n`` vertices facing the camera at pose (R, t), spread over the visible side."""
    Pc = mesh.vertices @ R.T + t
    nc = vertex_normals(mesh.vertices, mesh.faces) @ R.T
    front = np.flatnonzero(np.einsum("ij,ij->i", nc, Pc / np.linalg.norm(Pc, axis=1, keepdims=True)) < -0.3)
    return mesh.vertices[np.random.default_rng(seed).choice(front, n, replace=False)]


def body(X, uv, obj_id=1, image=PHOTO):
    return {"image": image, "instances": [{"obj_id": obj_id, "pairs": [{"model": list(map(float, m)),
                                                                        "pixel": list(map(float, p))}
                                                                       for m, p in zip(X, uv)]}]}


class Client:
    def __init__(self, url):
        self.url = url

    def request(self, method, path, data=None, raw=None, headers=None):
        payload = raw if raw is not None else (None if data is None else json.dumps(data).encode())
        req = urllib.request.Request(self.url.rstrip("/") + path, data=payload, method=method, headers=headers or {})
        try:
            with urllib.request.urlopen(req, timeout=60) as r:
                return r.status, r.read(), r.headers.get("Content-Type")
        except urllib.error.HTTPError as e:
            return e.code, e.read(), e.headers.get("Content-Type")

    def json(self, method, path, data=None, **kw):
        code, b, ctype = self.request(method, path, data, **kw)
        assert ctype == "application/json", (code, b[:200])
        return code, json.loads(b)


@pytest.fixture
def served(tmp_path):
    ws = make_workspace(tmp_path)
    dataset = tmp_path / "real"
    session = LabelSession(dataset, "train_real", ws["photos"], ws["camera"], MODELS)
    server = UIServer(session, "127.0.0.1", 0)
    th = threading.Thread(target=server.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True)
    th.start()
    yield {**ws, "dataset": dataset, "client": Client(server.url), "url": server.url, "root": tmp_path,
           "session": session}
    server.shutdown()
    server.server_close()
    th.join(10)


def test_images_config_and_solve_recover_the_pose(served):
    c, R, t, mesh = served["client"], served["R"], served["t"], served["mesh"]
    code, ims = c.json("GET", "/api/images")
    assert code == 200 and [(e["name"], e["status"]) for e in ims["images"]] == \
        [(PHOTO, "unlabelled"), ("fruit_0002.png", "unlabelled")]  # notes.txt is no photo
    code, cfg = c.json("GET", "/api/config")
    assert cfg["width"] == W and np.allclose(cfg["dist"], DIST) and [o["obj_id"] for o in cfg["objects"]] == [1, 2]
    assert [o["class"] for o in cfg["objects"]] == ["ripe", "unripe"]
    code, b, ctype = c.request("GET", f"/api/image/{PHOTO}")
    assert code == 200 and ctype == "image/png" and b == (served["photos"] / PHOTO).read_bytes()
    X = front_points(mesh, R, t, 8)
    code, r = c.json("POST", "/api/solve", body(X, photo_pixels(X, R, t)))
    assert code == 200, r
    e = r["instances"][0]
    assert np.linalg.norm(np.array(e["t"]) - t) < 0.05 and rotation_angle_deg(np.array(e["R"]) @ R.T) < 0.01
    assert e["rms_px"] < 1e-3 and len(e["errors_px"]) == 8
    ov = e["overlay"]  # in photo pixels: the reprojected points are where the pairs' pixels are
    np.testing.assert_allclose(ov["projected"], photo_pixels(X, R, t), atol=0.01)
    np.testing.assert_allclose(ov["axes"], photo_pixels(np.vstack([np.zeros(3), np.eye(3) * 30]), R, t), atol=0.02)
    outline = np.vstack(ov["contours"])
    sil_box = photo_pixels(mesh.vertices, R, t)
    assert outline[:, 0].min() >= sil_box[:, 0].min() - 1.5 and outline[:, 0].max() <= sil_box[:, 0].max() + 1.5


def test_every_refusal_is_400_with_one_line_and_the_server_lives_on(served):
    c, R, t, mesh, lab = served["client"], served["R"], served["t"], served["mesh"], served["session"].lab
    X = front_points(mesh, R, t, 6)
    uv = photo_pixels(X, R, t)
    line = np.array([[0, 0, 0], [10, 0, 0], [20, 0, 0], [30, 0, 0.0], [40, 0, 0]])
    P = np.random.default_rng(3).uniform(-30, 30, (10, 3))  # one pair's model point behind the camera
    P[-1] = [0, 0, -400.0]
    Pc = P + [0, 0, 300.0]
    mirrored = lab.distort_pixels(Pc[:, :2] / np.abs(Pc[:, 2:3]) * [K[0, 0], K[1, 1]] + K[:2, 2])
    on_a_line = lab.distort_pixels(np.array([[0, 0], [1, 1], [2, 2], [3, 3], [4, 4.0]]) * 10 + 100)
    cases = [
        (body(X[:3], uv[:3]), "needs at least 4 point pairs, got 3"),
        (body(line, uv[:5]), "model points are collinear"),
        (body(X[:5], on_a_line), "image points are collinear"),
        (body(P, mirrored), "puts points behind the camera"),
        (body(X, uv, image="nope.png"), "unknown image 'nope.png'"),
        (body(X, uv, image="../secret.txt"), "unknown image '../secret.txt'"),
        (body(X, uv, obj_id=7), "obj_id 7 is not in"),
        ({"image": PHOTO}, "expected {\"instances\""),
        ({"image": PHOTO, "instances": [{"obj_id": 1, "pairs": [{"model": [1, 2], "pixel": [3, 4]}] * 4}]},
         "instance 0: needs an integer obj_id and pairs"),
        ({"image": PHOTO, "instances": [{"obj_id": "one", "pairs": []}]}, "needs an integer obj_id"),
        ({"instances": []}, "needs \"image\""),
        ([1, 2], "must be a JSON object"),
    ]
    images.save_rgb(served["photos"] / "small.png", np.zeros((240, 320, 3), np.uint8))
    cases.append((body(X, uv, image="small.png"), "small.png: image is 320x240 but the camera is 640x480"))
    nan = body(X, uv)
    nan["instances"][0]["pairs"][0]["model"][0] = float("nan")
    cases.append((nan, "NaN or infinity"))
    for route in ("solve", "save"):
        for data, text in cases:
            code, r = c.json("POST", f"/api/{route}", data)
            assert code == 400 and text in r["error"] and "\n" not in r["error"], (route, text, r)
            assert c.json("GET", "/api/images")[0] == 200  # the server answers the next request
    for raw, text in ((b"{not json", "not valid JSON"), (b"\xff\xfe", "not valid JSON")):
        code, r = c.json("POST", "/api/solve", raw=raw, headers={"Content-Type": "application/json"})
        assert code == 400 and text in r["error"]
    assert not (served["dataset"] / "train_real").exists()  # no refused save wrote anything
    code, r = c.json("POST", "/api/pick", {"obj_id": 1, "view": {"yaw": "x"}, "pixel": [1, 2]})
    assert code == 400 and "view yaw must be a number" in r["error"]
    code, r = c.json("POST", "/api/pick", {"obj_id": 1, "view": {}, "pixel": [0, 0]})
    assert code == 400 and r["error"] == "no model surface under the cursor"
    code, r = c.json("POST", "/api/pick", {"obj_id": 1, "view": {}, "pixel": "centre"})
    assert code == 400 and "'pixel' must be [x, y]" in r["error"]
    code, r = c.json("POST", "/api/skip", {"image": PHOTO, "skipped": "yes"})
    assert code == 400 and "true or false" in r["error"]
    code, r = c.json("GET", "/api/model/1?size=abc")
    assert code == 400 and "view size must be a number" in r["error"]
    assert c.json("GET", "/api/config")[0] == 200


OUTSIDE = [
    "/api/image/..%2Fsecret.txt", "/api/image/../secret.txt", "/api/image/%2E%2E%2F%2E%2E%2Fetc%2Fpasswd",
    "/api/image/notes.txt", "/api/image/missing.png", "/api/labels/..%2Fsecret.txt", "/api/labels/missing.png",
    "/static/..%2Fui.py", "/static/../ui.py", "/static/nope.js", "/api/model/7", "/api/model/..%2F..", "/api/nothing",
    "/secret.txt", "/api/image/", "/api/image/photos%2F" + PHOTO, "/api/image/" + str(REPO / "README.md"),
]


def test_paths_outside_the_served_folders_are_404(served):
    c = served["client"]
    for path in OUTSIDE:
        code, b, ctype = c.request("GET", path)
        assert code == 404 and ctype == "application/json" and "error" in json.loads(b), (path, b[:100])
        assert b"outside the served folders" not in b
        assert c.request("GET", "/static/app.js")[0] == 200  # still serving
        for post in (path, path.replace("/api/image", "/api/solve")):
            code, b, _ = c.request("POST", post, raw=b"{}")
            assert code == 404, (post, b[:100])


def test_page_files_are_served_from_the_package(served):
    c = served["client"]
    code, b, ctype = c.request("GET", "/")
    assert code == 200 and ctype == "text/html" and b'<script src="/static/app.js">' in b
    for name, kind in (("app.js", "javascript"), ("style.css", "text/css")):
        code, b, ctype = c.request("GET", f"/static/{name}")
        assert code == 200 and kind in ctype and b == (REPO / "hwangmod" / "annotate" / "static" / name).read_bytes()
    assert b"http://" not in (REPO / "hwangmod" / "annotate" / "static" / "app.js").read_bytes()  # nothing fetched
    import tomllib

    data = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"]["hwangmod.annotate"]
    assert data == ["static/*"]  # the page ships with the package


def _ray_hit(mesh, K_, R, t, i, j):
    """Independent pick: the first intersection of pixel (i, j)'s ray with the mesh (Moller-Trumbore), model frame."""
    o = -R.T @ t
    d = R.T @ (np.linalg.inv(K_) @ [i, j, 1.0])
    v0, v1, v2 = (mesh.vertices[mesh.faces[:, k]] for k in range(3))
    e1, e2 = v1 - v0, v2 - v0
    p = np.cross(d, e2)
    det = np.einsum("ij,ij->i", e1, p)
    ok = np.abs(det) > 1e-12
    inv = np.where(ok, 1 / np.where(ok, det, 1), 0)
    s = o - v0
    u = np.einsum("ij,ij->i", s, p) * inv
    q = np.cross(s, e1)
    v = (q @ d) * inv
    tt = np.einsum("ij,ij->i", e2, q) * inv
    hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (tt > 0)
    return o + tt[hit].min() * d


def test_model_view_renders_and_picks_the_surface_under_the_pixel(served):
    c, mesh = served["client"], served["mesh"]
    code, r = c.json("GET", "/api/model/1?yaw=-40&pitch=15&zoom=0.9&size=160")
    assert code == 200 and r["view"] == {"yaw": -40.0, "pitch": 15.0, "zoom": 0.9, "size": 160}
    import base64

    png = cv2.imdecode(np.frombuffer(base64.b64decode(r["png"].split(",", 1)[1]), np.uint8), cv2.IMREAD_COLOR)
    assert png.shape == (160, 160, 3)
    Kv, Rv, tv = (np.array(r[k]) for k in ("K", "R", "t"))
    fg = np.any(png != png[0, 0], axis=2)
    # the rendered silhouette is the model's: its box is the projected vertices' box
    uv = (mesh.vertices @ Rv.T + tv) @ Kv.T
    uv = uv[:, :2] / uv[:, 2:]
    ys, xs = np.nonzero(fg)
    assert 0 < xs.min() and xs.max() < 159 and abs(xs.min() - uv[:, 0].min()) < 1.5 and abs(xs.max() - uv[:, 0].max()) < 1.5
    for i, j in ((80, 80), (60, 95), (101, 70), (int(xs.min()) + 3, int(np.median(ys)))):
        code, p = c.json("POST", "/api/pick", {"obj_id": 1, "view": r["view"], "pixel": [i + 0.2, j - 0.3]})
        assert code == 200 and p["pixel"] == [i, j]
        np.testing.assert_allclose(p["model"], _ray_hit(mesh, Kv, Rv, tv, i, j), atol=1e-6)
    # the obj 2 model in its own view
    code, r2 = c.json("GET", "/api/model/2")
    assert code == 200 and r2["view"]["size"] == 384


def test_save_equals_annotate_add_and_resave_replaces(served, tmp_path):
    c, R, t, mesh, ds = served["client"], served["R"], served["t"], served["mesh"], served["dataset"]
    X = front_points(mesh, R, t, 8)
    uv = photo_pixels(X, R, t) + np.random.default_rng(4).normal(0, 0.3, (8, 2))
    R2, t2 = rot_about([1, 0, 0], 0.7) @ R, t + [-45.0, 20.0, 30.0]  # a second (unripe) fruit, no photo of it needed
    X2 = front_points(read_ply_strict(MODELS / "obj_000002.ply"), R2, t2, 6, seed=5)
    two = body(X, uv)
    two["instances"] += body(X2, photo_pixels(X2, R2, t2), obj_id=2)["instances"]
    code, r = c.json("POST", "/api/save", two)
    assert code == 200 and (r["scene_id"], r["im_id"]) == (0, 0) and len(r["instances"]) == 2, r
    rep = validate_dataset(ds)
    assert rep.errors == 0 and rep.warnings == 0, [f.line() for f in rep.findings]
    code, lab = c.json("GET", f"/api/labels/{PHOTO}")
    assert lab["status"] == "labelled" and [e["obj_id"] for e in lab["instances"]] == [1, 2]
    np.testing.assert_allclose([p["pixel"] for p in lab["instances"][0]["pairs"]], uv)
    assert rotation_angle_deg(np.array(lab["instances"][0]["R"]) @ R.T) < 1.0
    # annotate add on the same pairs, into a dataset of the same name: the same files, byte for byte
    pts = tmp_path / "points.json"
    dump_points(pts, [(e["obj_id"], [p["model"] for p in e["pairs"]], [p["pixel"] for p in e["pairs"]])
                      for e in lab["instances"]])
    other = tmp_path / "cli" / "real"
    add_image(other, "train_real", served["photos"] / PHOTO, served["camera"], pts, models=MODELS)
    _same_tree(ds / "train_real", other / "train_real")
    # re-save with the second fruit removed: same image id, its masks gone, still clean
    code, r = c.json("POST", "/api/save", body(X, uv))
    assert code == 200 and (r["scene_id"], r["im_id"]) == (0, 0)
    sl = ds / "train_real" / "000000"
    assert len(jsonio.load_scene_gt(sl / "scene_gt.json")) == 1 and len(jsonio.load_scene_gt(sl / "scene_gt.json")[0]) == 1
    assert sorted(p.name for p in (sl / "mask").iterdir()) == ["000000_000000.png"]
    rep = validate_dataset(ds)
    assert rep.errors == 0 and rep.warnings == 0, [f.line() for f in rep.findings]
    # the second photo goes after it; skip marks survive a reload of the list
    assert c.json("POST", "/api/skip", {"image": "fruit_0002.png"})[1] == {"image": "fruit_0002.png", "skipped": True}
    st = {e["name"]: e["status"] for e in c.json("GET", "/api/images")[1]["images"]}
    assert st == {PHOTO: "labelled", "fruit_0002.png": "skipped"}
    code, r = c.json("POST", "/api/save", body(X, uv, image="fruit_0002.png"))
    assert (r["scene_id"], r["im_id"]) == (0, 1)
    assert c.json("GET", "/api/labels/fruit_0002.png")[1]["status"] == "labelled"
    assert validate_dataset(ds).errors == 0


def _same_tree(a: Path, b: Path):
    fa = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    fb = sorted(p.relative_to(b) for p in b.rglob("*") if p.is_file())
    assert fa == fb and len(fa) > 8
    for p in fa:
        assert (a / p).read_bytes() == (b / p).read_bytes(), p


def test_the_command_prints_the_url_and_serves(tmp_path):
    import subprocess
    import sys

    ws = make_workspace(tmp_path)
    proc = subprocess.Popen([sys.executable, "-m", "hwangmod", "annotate", "ui", str(tmp_path / "real"), "--images",
                             str(ws["photos"]), "--camera", str(ws["camera"]), "--models", str(MODELS), "--port", "0"],
                            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()
        assert "labelling 2 images" in line and "open http://127.0.0.1:" in line, (line, proc.stderr.read())
        url = line.split("open ", 1)[1].split()[0]
        code, ims = Client(url).json("GET", "/api/images")
        assert code == 200 and len(ims["images"]) == 2
    finally:
        proc.terminate()
        proc.wait(20)


# ---------------------------------------------------------------------------------------- the browser

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
CHROMEDRIVER = shutil.which("chromedriver")


@pytest.fixture
def browser():
    if not (CHROMIUM and CHROMEDRIVER):
        pytest.skip("browser test: chromium and chromedriver not installed (apt-get install chromium chromium-driver)")
    try:
        from selenium import webdriver
        from selenium.webdriver.chrome.service import Service
    except ImportError:
        pytest.skip("browser test: selenium not installed (pip install hwangmod[dev])")
    o = webdriver.ChromeOptions()
    o.binary_location = CHROMIUM
    for a in ("--headless=new", "--no-sandbox", "--disable-gpu", "--window-size=1440,860", "--force-device-scale-factor=1",
              "--disable-dev-shm-usage"):
        o.add_argument(a)
    d = webdriver.Chrome(service=Service(CHROMEDRIVER), options=o)  # the system driver: no Selenium Manager download
    yield d
    d.quit()


def _wait_idle(d, timeout=60):
    from selenium.webdriver.support.ui import WebDriverWait

    WebDriverWait(d, timeout, poll_frequency=0.05).until(lambda d: d.execute_script(
        "return window.hwangmodUI && window.hwangmodUI.idle && window.hwangmodUI.idle()"))


def _click_at(d, x, y, button="left"):
    from selenium.webdriver.common.actions.action_builder import ActionBuilder

    a = ActionBuilder(d)
    a.pointer_action.move_to_location(int(round(x)), int(round(y)))
    if button == "left":
        a.pointer_action.click()
    else:
        a.pointer_action.context_click()
    a.perform()


def _drag(d, x0, y0, x1, y1):
    from selenium.webdriver.common.actions.action_builder import ActionBuilder

    a = ActionBuilder(d)
    a.pointer_action.move_to_location(int(round(x0)), int(round(y0))).pointer_down()
    for f in (0.3, 0.6, 1.0):
        a.pointer_action.move_to_location(int(round(x0 + f * (x1 - x0))), int(round(y0 + f * (y1 - y0))))
    a.pointer_action.pointer_up()
    a.perform()


def _rect(d, el_id):
    return d.execute_script(f"const r = document.getElementById('{el_id}').getBoundingClientRect(); return [r.left, r.top];")


def _photo_click(d, uv):
    """Click where photo pixel uv is drawn now (the page's own image -> canvas map)."""
    left, top = _rect(d, "photo")
    cx, cy = d.execute_script("return window.hwangmodUI.toCanvas(arguments[0], arguments[1]);", float(uv[0]), float(uv[1]))
    w, h = d.execute_script("const c = document.getElementById('photo'); return [c.clientWidth, c.clientHeight];")
    assert 0 <= cx < w and 0 <= cy < h, "the point is outside the photo pane"
    _click_at(d, left + cx, top + cy)


@pytest.mark.slow
def test_label_a_photo_in_the_browser(served, browser, tmp_path):
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.actions.wheel_input import ScrollOrigin
    from selenium.webdriver.common.by import By

    d, R, t = browser, served["R"], served["t"]
    d.get(served["url"])
    _wait_idle(d)
    assert d.find_element(By.ID, "imageName").text.startswith(PHOTO)
    S = "return window.hwangmodUI"
    zoom0 = d.execute_script(S + ".img.zoom")
    # zoom the photo in around the fruit (wheel), so a click is a quarter pixel or finer
    centre = photo_pixels(np.zeros((1, 3)), R, t)[0]
    left, top = _rect(d, "photo")
    cx, cy = d.execute_script("return window.hwangmodUI.toCanvas(arguments[0], arguments[1]);", *map(float, centre))
    for _ in range(7):
        ActionChains(d).scroll_from_origin(ScrollOrigin.from_viewport(int(left + cx), int(top + cy)), 0, -100).perform()
    zoom = d.execute_script(S + ".img.zoom")
    assert zoom > 3.5
    # turn the model a little (drag), back to a view whose visible side faces the photo's camera
    mleft, mtop = _rect(d, "modelMarks")
    yaw0 = d.execute_script(S + ".view.yaw")
    _drag(d, mleft + 100, mtop + 200, mleft + 140, mtop + 200)
    _wait_idle(d)
    assert abs(d.execute_script(S + ".view.yaw") - (yaw0 + 20)) < 1.0
    _drag(d, mleft + 140, mtop + 200, mleft + 100, mtop + 200)
    _wait_idle(d)
    view = d.execute_script(S + ".render.view")
    assert abs(view["yaw"] - yaw0) < 1e-9
    # 10 pairs: a model point picked in the model pane, then its pixel clicked on the photo
    size = view["size"]
    targets = [(0.5 + 0.28 * np.cos(a), 0.5 + 0.28 * np.sin(a)) for a in np.linspace(0, 2 * np.pi, 9)[:-1]]
    targets += [(0.5, 0.5), (0.6, 0.38)]  # 10 pairs, spread to the limb: a near-sphere's pose needs depth spread
    for k, (fx, fy) in enumerate(targets):
        _click_at(d, mleft + fx * size, mtop + fy * size)
        _wait_idle(d)
        X = d.execute_script(S + ".insts[0].mp[arguments[0]]", k)
        assert X is not None, f"pick {k} missed the model"
        if k == 0:  # the first image point goes somewhere wrong, then is dragged to its place
            _photo_click(d, photo_pixels([X], R, t)[0] + [-12, 9])
            _wait_idle(d)
            a = d.execute_script("return window.hwangmodUI.toCanvas(...window.hwangmodUI.insts[0].px[0]);")
            b = d.execute_script("return window.hwangmodUI.toCanvas(arguments[0], arguments[1]);",
                                 *map(float, photo_pixels([X], R, t)[0]))
            _drag(d, left + a[0], top + a[1], left + b[0], top + b[1])
        else:
            _photo_click(d, photo_pixels([X], R, t)[0])
        _wait_idle(d)
        if k == 2:  # three pairs: the page shows the refusal as one line
            assert "needs at least 4 point pairs, got 3" in d.find_element(By.ID, "solveLine").text
    inst = d.execute_script(S + ".insts[0]")
    px = np.array(inst["px"])
    np.testing.assert_allclose(px, photo_pixels(np.array(inst["mp"]), R, t), atol=0.5 / zoom + 1e-6)
    res = inst["result"]
    assert res is not None, inst["error"]
    dt, dr = np.linalg.norm(np.array(res["t"]) - t), rotation_angle_deg(np.array(res["R"]) @ R.T)
    print(f"browser labelling: zoom {zoom:.2f}, pose error {dt:.3f} mm, {dr:.3f} deg, RMS {res['rms_px']:.3f} px")
    assert dt < 1.0 and dr < 1.0
    assert "RMS" in d.find_element(By.ID, "solveLine").text
    assert len(d.find_elements(By.CSS_SELECTOR, "#pairs tbody tr")) == 10
    # save (the key), validate, and the label equals annotate add's on the same pairs
    d.find_element(By.TAG_NAME, "body").send_keys("s")
    _wait_idle(d)
    assert "saved train_real/000000 image 0" in d.find_element(By.ID, "status").text
    d.find_element(By.TAG_NAME, "body").send_keys("0")  # zoom to fit again
    assert abs(d.execute_script(S + ".img.zoom") - zoom0) < 1e-9
    shot = tmp_path / "annotate_ui.png"  # the page with the overlay
    d.save_screenshot(str(shot))
    assert cv2.imread(str(shot)).shape[:2] == tuple(d.execute_script("return [window.innerHeight, window.innerWidth]"))
    if os.environ.get("HWANGMOD_UI_SCREENSHOT"):  # the docs' figure: docs/images/annotate_ui.png
        _docs_screenshot(shot, Path(os.environ["HWANGMOD_UI_SCREENSHOT"]))
    rep = validate_dataset(served["dataset"])
    assert rep.errors == 0 and rep.warnings == 0, [f.line() for f in rep.findings]
    pts = tmp_path / "points.json"
    dump_points(pts, [(1, inst["mp"], inst["px"])])
    other = tmp_path / "cli" / "real"
    add_image(other, "train_real", served["photos"] / PHOTO, served["camera"], pts, models=MODELS)
    _same_tree(served["dataset"] / "train_real", other / "train_real")
    # reload: the saved label is back; delete pair 10 (select its row, Delete), save again in place
    d.refresh()
    _wait_idle(d)
    d.execute_script("window.hwangmodUI.loadImage(0)")
    _wait_idle(d)
    assert len(d.execute_script(S + ".insts[0].px")) == 10 and d.execute_script(S + ".insts[0].result") is not None
    assert "labelled" in d.find_element(By.CSS_SELECTOR, "#images li").get_attribute("class")
    d.find_elements(By.CSS_SELECTOR, "#pairs tbody tr")[9].click()
    d.find_element(By.TAG_NAME, "body").send_keys("\ue017")  # Delete
    _wait_idle(d)
    assert len(d.execute_script(S + ".insts[0].px")) == 9
    d.find_element(By.ID, "save").click()
    _wait_idle(d)
    assert "saved train_real/000000 image 0" in d.find_element(By.ID, "status").text
    gt = jsonio.load_scene_gt(served["dataset"] / "train_real" / "000000" / "scene_gt.json")
    assert list(gt) == [0] and np.linalg.norm(gt[0][0]["cam_t_m2c"] - t) < 1.0
    assert len(jsonio.load_json(served["dataset"] / "train_real" / "000000" / "scene_labels.json")["0"]["instances"][0]["pairs"]) == 9
    # a second fruit (key a) of the other class: the model pane shows obj 2; then removed again
    d.find_element(By.TAG_NAME, "body").send_keys("a")
    _wait_idle(d)
    from selenium.webdriver.support.ui import Select

    Select(d.find_elements(By.CSS_SELECTOR, "#instances select")[1]).select_by_value("2")
    _wait_idle(d)
    assert d.execute_script(S + ".insts.map(i => i.obj_id)") == [1, 2] and d.execute_script(S + ".render.obj_id") == 2
    d.find_elements(By.CSS_SELECTOR, "#instances button")[1].click()
    _wait_idle(d)
    assert d.execute_script(S + ".insts.length") == 1
    # next image (key n), skip it (key k)
    d.find_element(By.TAG_NAME, "body").send_keys("n")
    _wait_idle(d)
    assert d.find_element(By.ID, "imageName").text.startswith("fruit_0002.png")
    d.find_element(By.TAG_NAME, "body").send_keys("k")
    _wait_idle(d)
    assert {e["name"]: e["status"] for e in served["client"].json("GET", "/api/images")[1]["images"]} == \
        {PHOTO: "labelled", "fruit_0002.png": "skipped"}


def _docs_screenshot(src: Path, dst: Path) -> None:
    """The screenshot as a palette PNG under 200 KB."""
    from PIL import Image

    im = Image.open(src).convert("RGB").quantize(colors=256, method=Image.Quantize.FASTOCTREE)
    dst.parent.mkdir(parents=True, exist_ok=True)
    im.save(dst, optimize=True)
    assert dst.stat().st_size < 200_000, dst.stat().st_size
