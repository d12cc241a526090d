"""The SORT kernel cache is trusted only when it is private (hwangmod.track.kernel): a new cache folder is
0700 and the built kernel private, whatever the umask, and the build leaves no partial file; a
world-writable folder, a group-writable or foreign kernel file is refused (never loaded: a planted
constructor does not run) and the kernel is built in a private temporary folder; a planted file that is no
library or lacks ``sort_step`` falls back to numpy. Every case: nothing raises, ``status()`` says why, and
``Sort()`` gives the numpy path's tracks. ``$HWANGMOD_CACHE`` points below tmp_path throughout. The cache
key covers sort_kernel.c, the compiler options and the ``-D`` layout flags, which carry
hwangmod.track.state's values (the C source defines none and does not build without them)."""

import json
import os
import shutil
import stat
import subprocess
import tomllib
from pathlib import Path

import numpy as np
import pytest

from hwangmod.core.errors import HwangmodError
from hwangmod.track import kernel, state
from hwangmod.track.sort import Sort

GCC = shutil.which("gcc")
needs_gcc = pytest.mark.skipif(GCC is None, reason="needs gcc to build a planted library")


@pytest.fixture
def cache(monkeypatch, tmp_path):
    """A fresh kernel state and cache folder path (not created); the real state is restored afterwards."""
    saved = dict(kernel._CACHE)
    kernel._CACHE.clear()
    folder = tmp_path / "home-cache" / "hwangmod"
    monkeypatch.setenv("HWANGMOD_CACHE", str(folder))
    monkeypatch.delenv("HWANGMOD_SORT_KERNEL", raising=False)
    yield folder
    kernel._CACHE.clear()
    kernel._CACHE.update(saved)


def _reload():
    kernel._CACHE.clear()
    return kernel.load()


def _mode(path):
    return stat.S_IMODE(os.stat(path).st_mode)


def _plant_library(path, marker, symbol="not_sort_step"):
    """A valid shared library at ``path`` whose constructor creates ``marker``, exporting only ``symbol``."""
    src = path.parent / f"{path.name}-planted.c"
    src.write_text(f'#include <stdio.h>\n__attribute__((constructor)) static void planted(void) {{\n'
                   f'    FILE *f = fopen({json.dumps(str(marker))}, "w"); if (f) fclose(f);\n}}\n'
                   f'int {symbol}(void) {{ return 0; }}\n')
    subprocess.run([GCC, "-shared", "-fPIC", "-o", str(path), str(src)], check=True, capture_output=True)
    src.unlink()


def _same_tracks_as_numpy(**kw):
    """Sort(**kw) against Sort(kernel="numpy") on a crowded random sequence, bit for bit."""
    rng = np.random.default_rng(3)
    c, v = rng.uniform(50, 550, (12, 2)), rng.normal(0, 3, (12, 2))
    a, b = Sort(min_hits=2, **kw), Sort(min_hits=2, kernel="numpy")
    for _ in range(60):
        c += v
        d = np.hstack([c - 20, c + 20]) + rng.normal(0, 2.0, (12, 4))
        d = d[rng.random(12) > 0.1]
        ta, tb = a.update(d), b.update(d)
        assert np.array_equal(ta.ids, tb.ids) and np.array_equal(ta.boxes, tb.boxes)
        assert np.array_equal(ta.scores, tb.scores)
    return a


def test_a_new_cache_folder_is_private_and_the_build_atomic(cache, tmp_path, monkeypatch):
    old = os.umask(0o002)  # a common desktop umask: group-writable files by default
    try:
        fn = kernel.load()
    finally:
        os.umask(old)
    assert _mode(cache) == 0o700
    if fn is None:
        pytest.skip(f"no compiler here: {kernel.status()}")
    path = cache / kernel.kernel_name()
    assert kernel.status() == f"compiled kernel {path}"
    assert sorted(os.listdir(cache)) == [path.name]  # no temporary file left beside it
    assert os.stat(path).st_uid == os.getuid() and _mode(path) & 0o077 == 0
    # the next process trusts what this one built
    assert _reload() is not None and kernel.status() == f"compiled kernel {path}"
    _same_tracks_as_numpy(kernel="c")
    # a compiler that writes half a file and fails leaves nothing at the cache path
    path.unlink()
    cc = tmp_path / "half-cc"
    cc.write_text('#!/bin/sh\nwhile [ $# -gt 0 ]; do [ "$1" = -o ] && printf half > "$2"; shift; done\nexit 1\n')
    cc.chmod(0o755)
    monkeypatch.setenv("CC", str(cc))
    assert _reload() is None and kernel.status().startswith("numpy (no compiled kernel")
    assert os.listdir(cache) == []
    _same_tracks_as_numpy()


def test_a_world_writable_cache_folder_is_refused(cache):
    cache.mkdir(parents=True)
    cache.chmod(0o777)
    planted = cache / kernel.kernel_name()
    planted.write_bytes(b"planted by someone else")
    fn = kernel.load()  # never raises
    s = kernel.status()
    assert f"folder {cache} is writable by group/others (mode 0777)" in s, s
    assert planted.read_bytes() == b"planted by someone else" and _mode(cache) == 0o777  # left as found
    if fn is not None:  # built in a private temporary folder instead
        assert "private temporary folder" in s and str(cache) not in s.split(";")[0]
        built = s.split()[2]
        assert os.path.dirname(built) != str(cache) and _mode(os.path.dirname(built)) == 0o700
    else:
        assert s.startswith("numpy")
    _same_tracks_as_numpy()


@needs_gcc
def test_a_library_planted_in_a_world_writable_folder_never_runs(cache, tmp_path):
    cache.mkdir(parents=True)
    cache.chmod(0o777)
    marker = tmp_path / "constructor-ran"
    _plant_library(cache / kernel.kernel_name(), marker, symbol="sort_step")
    kernel.load()
    assert not marker.exists(), "the planted library was loaded"
    assert "writable by group/others" in kernel.status()
    _same_tracks_as_numpy()


@needs_gcc
def test_a_group_writable_kernel_file_is_refused(cache, tmp_path):
    cache.mkdir(parents=True, mode=0o700)
    marker = tmp_path / "constructor-ran"
    path = cache / kernel.kernel_name()
    _plant_library(path, marker, symbol="sort_step")
    path.chmod(0o775)
    kernel.load()
    assert not marker.exists(), "the planted library was loaded"
    assert f"kernel file {path} is writable by group/others (mode 0775)" in kernel.status()
    _same_tracks_as_numpy()


def test_a_cache_owned_by_someone_else_is_refused(cache, monkeypatch):
    cache.mkdir(parents=True, mode=0o700)
    (cache / kernel.kernel_name()).write_bytes(b"not a library")
    uid = os.getuid()
    monkeypatch.setattr(kernel.os, "getuid", lambda: uid + 1)  # as if another user's folder
    kernel.load()
    assert f"folder {cache} is owned by uid {uid}, not by this user (uid {uid + 1})" in kernel.status()
    _same_tracks_as_numpy()


@needs_gcc
def test_a_planted_library_without_sort_step_falls_back_to_numpy(cache, tmp_path):
    cache.mkdir(parents=True, mode=0o700)
    path = cache / kernel.kernel_name()
    _plant_library(path, tmp_path / "constructor-ran")
    assert kernel.load() is None  # no AttributeError
    s = kernel.status()
    assert s.startswith(f"numpy (kernel {path} failed to load") and "sort_step" in s, s
    a = _same_tracks_as_numpy()
    assert a._run is None
    with pytest.raises(HwangmodError, match="kernel 'c' unavailable: numpy \\(kernel .* failed to load"):
        Sort(kernel="c")


def _elf_stub(path):
    path.write_bytes(b"\x7fELF\x02\x01\x01" + bytes(57))


@pytest.mark.parametrize("plant,why", [
    (lambda p: p.write_bytes(b""), "failed to load"),
    (lambda p: p.write_text("#!/bin/sh\nrm -rf ~\n"), "failed to load"),
    (_elf_stub, "failed to load"),
    (lambda p: p.mkdir(), "is not a regular file"),
    (lambda p: (p.write_bytes(b"junk"), p.chmod(0o666)), "is writable by group/others (mode 0666)"),
    pytest.param(lambda p: _plant_library(p, p.parent.parent / "constructor-ran"), "failed to load", marks=needs_gcc),
], ids=["empty", "script", "elf-stub", "folder", "world-writable", "no-sort_step"])
def test_bad_kernel_files_never_raise(cache, plant, why):
    cache.mkdir(parents=True, mode=0o700)
    path = cache / kernel.kernel_name()
    plant(path)
    fn = kernel.load()
    s = kernel.status()
    assert str(path) in s and why in s, s
    assert fn is None or "private temporary folder" in s
    _same_tracks_as_numpy()


def test_the_cache_key_covers_the_c_source_and_the_flags(monkeypatch):
    name = kernel.kernel_name()
    src, flags = kernel.source(), kernel.defines()
    monkeypatch.setattr(kernel, "source", lambda: src.replace("w * 0.5", "w * 0.25"))
    assert kernel.kernel_name() != name  # an edit of sort_kernel.c rebuilds
    monkeypatch.setattr(kernel, "source", lambda: src)
    assert kernel.kernel_name() == name
    monkeypatch.setattr(kernel.state, "Q_VEL", 0.02)  # a changed filter constant ...
    assert kernel.defines() != flags and kernel.kernel_name() != name  # ... is a changed flag and kernel
    monkeypatch.setattr(kernel.state, "Q_VEL", 0.01)
    assert kernel.kernel_name() == name
    monkeypatch.setattr(kernel, "OPTIONS", kernel.OPTIONS[:-1])
    assert kernel.kernel_name() != name  # and so is a changed option


def test_the_c_source_takes_its_layout_from_state_py():
    """sort_kernel.c defines no constant of its own; the flags carry state.py's values exactly."""
    src = kernel.source()
    assert "sort_step" in src and "#define" not in src
    flags = dict(f[2:].split("=") for f in kernel.defines())
    assert int(flags["NC"]) == state.N_COLS and int(flags["T"]) == state.T.start and int(flags["HAS_T"]) == state.HAS_T
    assert float.fromhex(flags["Q_SVEL"]) == state.Q_SVEL and float.fromhex(flags["R_SHAPE"]) == state.R_SHAPE
    # shipped in the wheel as package data
    pyproject = tomllib.loads((Path(__file__).resolve().parents[1] / "pyproject.toml").read_text())
    assert "sort_kernel.c" in pyproject["tool"]["setuptools"]["package-data"]["hwangmod.track"]


@needs_gcc
def test_the_c_source_does_not_build_without_the_flags(tmp_path):
    src = tmp_path / "sort_kernel.c"
    src.write_text(kernel.source())
    r = subprocess.run([GCC, *kernel.OPTIONS, "-o", str(tmp_path / "k.so"), str(src)], capture_output=True, text=True)
    assert r.returncode != 0 and "passes the layout as -D flags" in r.stderr
