"""The RGB quality keys of ``[render]``: their types, checks and the denoiser names (no bpy).

A scene preset's ``[render]`` may set them as its measured default (:mod:`hwangmod.scene.presets`), a
job's ``[render]`` overrides them (:mod:`hwangmod.farm.job`, which also holds the fallback defaults), and
:mod:`hwangmod.render.blender` applies them. bench/quality.py measures which values a preset needs.
"""

from __future__ import annotations

from hwangmod.core.config import Field as F
from hwangmod.core.config import non_negative, positive

# [render] denoiser -> the quality of Cycles' bundled Open Image Denoise (None: no denoiser). All run on the
# CPU after the render, from the Combined, albedo and normal passes; "balanced" and "fast" trade detail
# for time (measured in bench/quality.py, docs/rendering.md "Sample budgets").
DENOISERS = {"none": None, "oidn": "HIGH", "oidn-balanced": "BALANCED", "oidn-fast": "FAST"}

# default None: "not set here" (a preset that leaves a key out defers to the job's fallback)
RENDER_QUALITY = {
    "samples": F(int, None, positive),
    "adaptive_threshold": F(float, None, non_negative),  # 0 = adaptive sampling off
    "denoiser": F("choice", None, choices=tuple(DENOISERS)),
    "light_bounces": F(int, None, non_negative),
}
