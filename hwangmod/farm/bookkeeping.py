"""What a render run records beside the scenes, and what makes a scene count as done.

* ``made_with`` — every scene's ``scene_spec.json`` carries what its bytes depend on: the job seed, a
  digest of the scene preset, the sampling inputs (views, image size, K, sequence), the render, effects,
  depth-noise and annotation settings, a digest of the models' models_info, and the library versions
  (:func:`library_versions`). A folder counts as a complete scene of a job only when its ``made_with``
  equals the job's; otherwise :func:`check_complete` names the first key that differs and both values
  (exit 2, nothing deleted; ``render --force`` renders those scenes again).
* claims — a process renders scene k only while it holds ``<out>/.hwangmod/<split>/claims/<k>.json``
  (created with O_EXCL: host, pid, time; its mtime is refreshed at each stage). A claim of a dead process
  on this host, or one not refreshed for :data:`CLAIM_STALE_S` on another host, is taken over. So
  processes that share an output folder share the work instead of doing it twice.
* interrupts — :func:`exit_on_signal`: SIGINT / SIGTERM end the run within a moment even inside a Cycles
  render (which holds no Python frame that could raise): one line on stderr, exit code 128 + the signal
  (130 for Ctrl-C, 143 for SIGTERM). A scene being written is abandoned in its temporary folder, which the
  next run removes, so a rerun resumes to the same bytes.

Progress markers, done/failed records and claims all live in ``<out>/.hwangmod/<split>/``, never inside
scene folders.
"""

from __future__ import annotations

import hashlib
import json
import os
import signal
import socket
import sys
import threading
import time
from importlib import metadata
from pathlib import Path

from hwangmod.bop import layout
from hwangmod.core.atomic import write_text_atomic
from hwangmod.core.errors import HwangmodError
from hwangmod.sensor import effects

STATE_DIR = ".hwangmod"
CLAIMS_DIR = "claims"
CLAIM_STALE_S = 3600.0  # a claim from another host not refreshed for this long is taken over
# the distributions whose version can change a dataset's bytes (bpy carries Cycles and OIDN)
BYTE_PACKAGES = ("numpy", "scipy", "trimesh", "opencv-contrib-python-headless", "pymeshlab", "fast-simplification",
                 "imageio", "OpenEXR", "bpy")
MADE_WITH = "made_with"


def state_dir(root, split: str) -> Path:
    return Path(root) / STATE_DIR / split


# ------------------------------------------------------------------ made_with: what a scene's bytes depend on
def library_versions() -> dict:
    """{package: version} of hwangmod, Python and :data:`BYTE_PACKAGES` (absent packages left out)."""
    out = {"python": ".".join(map(str, sys.version_info[:3]))}
    for name in ("hwangmod", *BYTE_PACKAGES):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            pass
    return out


def _digest(obj) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()[:16]


def made_with(spec) -> dict:
    """The ``made_with`` record of a job (a :class:`hwangmod.farm.job.JobSpec`): plain JSON values."""
    s = spec.sampling()
    info = Path(spec.job["models"]) / layout.MODELS_INFO
    render = {k: v for k, v in spec.render.items() if k not in ("threads", "quality_from")}
    return {
        "seed": int(spec.job["seed"]),
        "preset": {"file": Path(spec.job["scene"]).name, "digest": _digest(spec.preset)},
        "sampling": {"views": s.views, "width": s.width, "height": s.height,
                     "K": [[float(x) for x in row] for row in s.K], "sequence": s.sequence},
        "render": json.loads(json.dumps(render, default=str)),
        "effects": json.loads(json.dumps(spec.effects, default=str)) if effects.enabled(spec.effects) else None,
        "depth_noise": dict(spec.depth_noise),
        "annotate": dict(spec.annotate),
        "models": _digest(info.read_text()) if info.exists() else None,
        "versions": library_versions(),
    }


def _first_difference(a, b, path=""):
    """(dotted key, value in a, value in b) of the first difference, or None."""
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            d = _first_difference(a.get(k), b.get(k), f"{path}.{k}" if path else k)
            if d:
                return d
        return None
    return None if a == b else (path, a, b)


def scene_made_with(scene_dir: Path, split: str):
    """The ``made_with`` record in a scene folder's scene_spec.json; None where absent or unreadable."""
    p = layout.SceneLayout(scene_dir, split).scene_spec
    try:
        return json.loads(p.read_text()).get(MADE_WITH)
    except (OSError, ValueError, AttributeError):
        return None


def check_complete(spec, scenes, force: bool = False) -> list[int]:
    """The scenes among ``scenes`` (complete folders) that were made with another job: [] when all match.
    Without ``force`` the first mismatch raises one line naming the scene, the key and both values."""
    want = made_with(spec)
    split_dir = spec.out / spec.job["split"]
    stale = []
    for k in sorted(scenes):
        got = scene_made_with(split_dir / layout.scene_name(k), spec.job["split"])
        d = ("made_with", "absent (not rendered by this hwangmod)", "this job's") if got is None else \
            _first_difference(got, want)
        if d is None:
            continue
        if not force:
            key, there, here = d
            raise HwangmodError(f"scene {layout.scene_name(k)} was made with another job ({key}: {there!r} there, "
                                f"{here!r} in this job); nothing was changed: render into another --out, or "
                                "--force to render the mismatched scenes again", split_dir / layout.scene_name(k))
        stale.append(k)
    return stale


def versions_differ(records) -> dict:
    """{package: sorted versions} for the packages whose version differs among ``made_with`` records."""
    seen: dict[str, set] = {}
    for r in records:
        for name, v in ((r or {}).get("versions") or {}).items():
            seen.setdefault(name, set()).add(v)
    return {name: sorted(vs) for name, vs in seen.items() if len(vs) > 1}


# ------------------------------------------------------------------ claims: processes sharing a folder
def _claim_path(root, split: str, k: int) -> Path:
    return state_dir(root, split) / CLAIMS_DIR / f"{k:06d}.json"


def _claim_record() -> str:
    return json.dumps({"host": socket.gethostname(), "pid": os.getpid(), "time": time.time()})


def _claim_is_stale(path: Path) -> bool:
    try:
        rec = json.loads(path.read_text())
        age = time.time() - path.stat().st_mtime
    except (OSError, ValueError):
        return True  # half-written or gone: take it
    if rec.get("host") != socket.gethostname():
        return age > CLAIM_STALE_S
    try:
        os.kill(int(rec["pid"]), 0)
    except ProcessLookupError:
        return True
    except (OSError, ValueError, TypeError, KeyError):
        return False
    return False


def _owns(path: Path) -> bool:
    try:
        rec = json.loads(path.read_text())
    except (OSError, ValueError):
        return False
    return rec.get("host") == socket.gethostname() and rec.get("pid") == os.getpid()


def claim_scene(root, split: str, k: int) -> bool:
    """Take scene k for this process: True when it is ours (new, already ours, or a stale claim taken over)."""
    p = _claim_path(root, split, k)
    p.parent.mkdir(parents=True, exist_ok=True)
    try:
        fd = os.open(p, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
    except FileExistsError:
        if _owns(p):
            return True
        if not _claim_is_stale(p):
            return False
        write_text_atomic(p, _claim_record())
        time.sleep(0.05)  # another process taking over the same stale claim writes last: let it show
        return _owns(p)
    with os.fdopen(fd, "w") as f:
        f.write(_claim_record())
    return True


def refresh_claim(root, split: str, k: int) -> None:
    """Mark the claim on scene k as alive (its mtime)."""
    try:
        os.utime(_claim_path(root, split, k))
    except OSError:
        pass


def release_claim(root, split: str, k: int) -> None:
    p = _claim_path(root, split, k)
    if _owns(p):
        p.unlink(missing_ok=True)


# ------------------------------------------------------------------ interrupts
class exit_on_signal:
    """Context manager: SIGINT / SIGTERM print ``message()`` and end the process with 128 + signal.

    Python runs signal handlers only between bytecodes of the main thread, and a Cycles render keeps the
    main thread inside C for minutes. So the handlers only note the signal, and ``signal.set_wakeup_fd``
    wakes a watcher thread (Cycles releases the GIL while it renders), which exits. Outside the main thread
    (where signals cannot be handled) it does nothing."""

    def __init__(self, message):
        self.message = message
        self._active = False

    def __enter__(self):
        if threading.current_thread() is not threading.main_thread():
            return self
        self._r, self._w = os.pipe()
        os.set_blocking(self._w, False)
        self._old = {s: signal.signal(s, lambda *_: None) for s in (signal.SIGINT, signal.SIGTERM)}
        self._old_fd = signal.set_wakeup_fd(self._w)
        self._active = True
        threading.Thread(target=self._watch, daemon=True, name="hwangmod-signal").start()
        return self

    def _watch(self):
        while True:
            try:
                b = os.read(self._r, 1)
            except OSError:
                b = b""
            if not b or not self._active:
                os.close(self._r)
                return
            if b[0] in (signal.SIGINT, signal.SIGTERM):
                break
            if self._old_fd >= 0:  # another signal (asyncio's SIGCHLD, say): hand it to the previous fd
                try:
                    os.write(self._old_fd, b)
                except OSError:
                    pass
        sig = b[0]
        try:
            sys.stdout.flush()
            sys.stderr.write(f"\nhwangmod: {signal.Signals(sig).name}: {self.message()}\n")
            sys.stderr.flush()
        finally:
            os._exit(128 + sig)

    def __exit__(self, *exc):
        if not self._active:
            return False
        self._active = False
        signal.set_wakeup_fd(self._old_fd)
        for s, h in self._old.items():
            signal.signal(s, h)
        os.close(self._w)  # the watcher's read returns b"", it closes its end and ends
        return False
