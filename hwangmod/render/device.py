"""Which device Cycles renders on: ``[render] device = "auto" | "cpu" | "cuda" | "optix"``.

``auto`` tries OptiX, then CUDA, as Cycles reports them (``CyclesPreferences.get_devices_for_type``), and
falls back to the CPU; naming ``cuda`` or ``optix`` on a machine without such a GPU is an error, not a
silent CPU render. Every GPU of the chosen kind is enabled, the CPU is not mixed in (a slow CPU "device"
beside a GPU makes the GPU wait on the CPU's tiles). Tiles: GPUs render the whole image as one tile
(Cycles' default 2048 px tile); the CPU keeps Blender's threads (``[render] threads``, 0 = all cores).
Needs bpy (only ``hwangmod/render/`` imports it).
"""

from __future__ import annotations

import contextlib
import os
import re
import sys
import tempfile

from hwangmod.core.errors import HwangmodError

DEVICES = ("auto", "cpu", "cuda", "optix")
AUTO_ORDER = ("OPTIX", "CUDA")


def nvidia_driver_present() -> bool:
    """An NVIDIA driver on this machine (its device node or libcuda)? Without one ``auto`` does not ask
    Cycles, which would log "CUEW initialization failed" on every CPU-only machine."""
    import ctypes.util
    from pathlib import Path

    return Path("/dev/nvidiactl").exists() or ctypes.util.find_library("cuda") is not None


# Cycles' lines when a GPU backend's library is missing (CUDA, HIP, ...): noise, not the program's.
_BACKEND_NOISE = re.compile(rb"EW initialization failed")


@contextlib.contextmanager
def _drop_backend_noise():
    """Cycles logs "CUEW initialization failed" (and HIPEW ...) from C on stdout/stderr while it looks for
    GPUs; drop those lines, pass every other one through."""
    saved, spools = [], []
    for fd, stream in ((1, sys.stdout), (2, sys.stderr)):
        stream.flush()
        spool = tempfile.TemporaryFile()
        saved.append((fd, os.dup(fd), stream))
        spools.append(spool)
        os.dup2(spool.fileno(), fd)
    try:
        yield
    finally:
        for (fd, old, stream), spool in zip(saved, spools):
            os.dup2(old, fd)
            os.close(old)
            spool.seek(0)
            kept = b"".join(ln for ln in spool.read().splitlines(keepends=True) if not _BACKEND_NOISE.search(ln))
            spool.close()
            if kept:
                stream.buffer.write(kept) if hasattr(stream, "buffer") else stream.write(kept.decode(errors="replace"))
                stream.flush()


def _gpus(prefs, kind: str) -> list:
    try:
        prefs.compute_device_type = kind
        with _drop_backend_noise():
            prefs.refresh_devices()
        return [d for d in prefs.get_devices_for_type(kind) if d.type == kind]
    except (TypeError, ValueError, RuntimeError):  # this Blender build lacks the backend
        return []


def select_device(bpy, want: str = "auto") -> str:
    """Set the scene's Cycles device -> the one used: "CPU", "CUDA" or "OPTIX" (with the GPU names)."""
    if want not in DEVICES:
        raise HwangmodError(f"[render] device must be one of {', '.join(DEVICES)}, got {want!r}")
    sc = bpy.context.scene
    if want == "cpu":
        sc.cycles.device = "CPU"
        return "CPU"
    prefs = bpy.context.preferences.addons["cycles"].preferences
    driver = nvidia_driver_present()
    kinds = (AUTO_ORDER if driver else ()) if want == "auto" else (want.upper(),)
    if want != "auto" and not driver:
        raise HwangmodError(f"[render] device = {want!r}, but Cycles finds no {want.upper()} GPU here (no NVIDIA "
                            "driver); use \"auto\" or \"cpu\"")
    for kind in kinds:
        gpus = _gpus(prefs, kind)
        if gpus:
            for d in prefs.devices:
                d.use = d.type == kind
            sc.cycles.device = "GPU"
            return f"{kind} ({', '.join(d.name for d in gpus)})"
    if want != "auto":
        raise HwangmodError(f"[render] device = {want!r}, but Cycles finds no {want.upper()} GPU here; "
                            "use \"auto\" or \"cpu\"")
    prefs.compute_device_type = "NONE"
    sc.cycles.device = "CPU"
    return "CPU"
