"""Which device Cycles renders on: ``[render] device = "auto" | "cpu" | "cuda" | "optix"``.

``auto`` tries OptiX, then CUDA, as Cycles reports them (``CyclesPreferences.get_devices_for_type``), and
falls back to the CPU; naming ``cuda`` or ``optix`` on a machine without such a GPU is an error, not a
silent CPU render. Every GPU of the chosen kind is enabled, the CPU is not mixed in (a slow CPU "device"
beside a GPU makes the GPU wait on the CPU's tiles). Tiles: GPUs render the whole image as one tile
(Cycles' default 2048 px tile); the CPU keeps Blender's threads (``[render] threads``, 0 = all cores).
Needs bpy (only ``hwangmod/render/`` imports it).
"""

from __future__ import annotations

from hwangmod.errors import HwangmodError

DEVICES = ("auto", "cpu", "cuda", "optix")
AUTO_ORDER = ("OPTIX", "CUDA")


def nvidia_driver_present() -> bool:
    """An NVIDIA driver on this machine (its device node or libcuda)? Without one ``auto`` does not ask
    Cycles, which would log "CUEW initialization failed" on every CPU-only machine."""
    import ctypes.util
    from pathlib import Path

    return Path("/dev/nvidiactl").exists() or ctypes.util.find_library("cuda") is not None


def _gpus(prefs, kind: str) -> list:
    try:
        prefs.compute_device_type = kind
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
    kinds = (AUTO_ORDER if nvidia_driver_present() else ()) if want == "auto" else (want.upper(),)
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
