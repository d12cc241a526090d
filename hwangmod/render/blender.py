"""Build a Blender scene from a SceneSpec and render every view (Cycles, CPU, persistent data).

Units: the spec is in mm; Blender works in metres — :data:`hwangmod.core.geometry.M_PER_MM` converts, here
only. Mesh data is scaled to metres once, so object matrices carry no scale for fruit (BOP poses stay pure
rotations). Index pass: the ids of :mod:`hwangmod.scene.spec` (fruit ``FRUIT_ID0 + gt_id``, occluders
``OCCLUDER_ID0 + j``, dome ``DOME_ID``, sky 0). Reads only the spec (never the sampler) and the meshes.
"""

from __future__ import annotations

import os
import re
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from hwangmod.core.errors import require
from hwangmod.core.geometry import M_PER_MM, blender_camera_params, blender_matrix_world
from hwangmod.render import materials, vegetation, world
from hwangmod.render.device import select_device
from hwangmod.render.exr import read_passes
from hwangmod.scene.index_pass import DOME_ID, OCCLUDER_ID0, fruit_index
from hwangmod.scene.render_settings import DENOISERS
from hwangmod.scene.spec import Passes, SceneSpec, View


def _bpy():
    import sys

    if "bpy" not in sys.modules and "pymeshlab" in sys.modules:
        try:
            import bpy  # noqa: F401
        except ImportError:
            from hwangmod.core.errors import HwangmodError

            raise HwangmodError("bpy cannot be imported after pymeshlab in one process (both bundle Embree): "
                                "import bpy first, or run mesh preparation and rendering separately") from None
    return require("bpy", "render")


def _matrix(R, t_mm, scale=1.0):
    from mathutils import Matrix

    M = np.eye(4)
    M[:3, :3] = np.asarray(R, float) * scale
    M[:3, 3] = np.asarray(t_mm, float) * M_PER_MM
    return Matrix(M.tolist())


RGB, LABELS = "rgb", "labels"
LABEL_FILTER_WIDTH_PX = 0.01  # Blender's smallest pixel filter: the label render samples at pixel centres
LABEL_FILTER = "blackman_harris"  # at 0.01 px its first sample is ~1e-5 px off centre (box: 5e-4 px at any width)
PIXEL_FILTERS = {"blackman_harris": "BLACKMAN_HARRIS", "gaussian": "GAUSSIAN", "box": "BOX"}


def needs_label_pass(render_cfg: dict) -> bool:
    """Whether the RGB filter is wider than the label filter, so labels need their own 1-sample render.

    Cycles writes the depth and object-index passes from each pixel's first sample only, and places that
    sample at the filter's importance table looked up at 0.5: not exactly the pixel centre, but
    ~3.6e-4 x filter width px from it (measured with bpy 5.0.1, bench/label_offset.py: (+5.3e-4, -5.3e-4)
    px in OpenCV (u, v) at 1.5 px; ~1e-5 px at 0.01 px, about the float32 resolution of Cycles' raster
    coordinates). It is not jittered: every sample count and seed gives the same labels. A mask edge
    passing within that distance of a pixel centre therefore flips the pixel: rare (1 in 42,160 visible
    pixels of a canopy render at 1.5 px) but not exact. The offset also depends on the filter type (a box
    filter's is 5e-4 px at any width), so labels always come from Blackman-Harris at 0.01 px, which is
    exact to float32; an RGB render with exactly those settings is its own label render."""
    return (render_cfg.get("filter_width", LABEL_FILTER_WIDTH_PX) > LABEL_FILTER_WIDTH_PX
            or render_cfg.get("pixel_filter", LABEL_FILTER) != LABEL_FILTER)


class BlenderRenderer:
    """The Cycles :class:`hwangmod.scene.spec.Engine`, one per process: ``build(spec, assets)`` builds a
    scene, ``render_view(view)`` renders one view -> :class:`~hwangmod.scene.spec.Passes`, ``close()``
    removes its temporary EXR folder. ``device`` is the Cycles device found at the first build.

    RGB uses the job's pixel filter (Blackman-Harris 1.5 px by default: anti-aliased edges). Depth and index
    come from a second, 1-sample render of the same built scene at LABEL_FILTER_WIDTH_PX (see
    :func:`needs_label_pass`), so labels do not depend on the RGB filter."""

    def __init__(self, render_cfg: dict):
        self.cfg = render_cfg
        self.bpy = _bpy()
        self._mesh_cache: dict[str, object] = {}
        self._tmp = tempfile.TemporaryDirectory(prefix="hwangmod-exr-")
        self.label_pass = needs_label_pass(render_cfg)
        self.label_seconds = 0.0  # time spent in label renders so far (the runner reports it as a stage)
        self._device_choice = render_cfg.get("device", "auto")  # after the first scene: the device found
        self.device = ""
        # on_progress(view, samples_done, samples_total, status): called during each RGB render from Cycles'
        # status messages (see _render_stats); view counts this scene's renders from 0. None: no hook at all
        self.on_progress = None
        self._view_no = -1

    def _settings(self, which: str) -> None:
        """Switch the built scene between the RGB render (the job's samples, filter, denoiser, bounces) and
        the label render (1 sample, filter LABEL_FILTER_WIDTH_PX, no denoiser, no bounces)."""
        sc, cfg = self.bpy.context.scene, self.cfg
        rgb = which == RGB
        sc.cycles.samples = cfg["samples"] if rgb else 1
        sc.cycles.use_adaptive_sampling = rgb and cfg["adaptive_threshold"] > 0
        if sc.cycles.use_adaptive_sampling:
            sc.cycles.adaptive_threshold = cfg["adaptive_threshold"]
        oidn = DENOISERS[cfg["denoiser"]] if rgb else None
        sc.cycles.use_denoising = oidn is not None
        if oidn is not None:
            sc.cycles.denoiser = "OPENIMAGEDENOISE"
            sc.cycles.denoising_quality = oidn
        sc.cycles.max_bounces = cfg["light_bounces"] if rgb else 0
        sc.cycles.filter_width = cfg["filter_width"] if rgb else LABEL_FILTER_WIDTH_PX
        sc.cycles.pixel_filter_type = PIXEL_FILTERS[cfg.get("pixel_filter", LABEL_FILTER) if rgb else LABEL_FILTER]

    # ------------------------------------------------------------------ setup
    def _reset(self):
        bpy = self.bpy
        bpy.ops.wm.read_factory_settings(use_empty=True)
        self._mesh_cache.clear()
        sc = bpy.context.scene
        cfg = self.cfg
        sc.render.engine = "CYCLES"
        self.device = select_device(bpy, self._device_choice)  # preferences reset with the factory settings
        self._device_choice = "cpu" if self.device == "CPU" else self.device.split()[0].lower()
        self._settings(RGB)
        sc.render.resolution_x, sc.render.resolution_y = cfg["width"], cfg["height"]
        sc.render.resolution_percentage = 100
        sc.render.use_persistent_data = True
        if cfg["threads"]:
            sc.render.threads_mode = "FIXED"
            sc.render.threads = cfg["threads"]
        sc.view_settings.view_transform = "Standard"
        vl = sc.view_layers[0]
        vl.use_pass_z = True
        vl.use_pass_object_index = True
        s = sc.render.image_settings
        s.media_type = "MULTI_LAYER_IMAGE"
        s.file_format = "OPEN_EXR_MULTILAYER"
        s.color_depth = "32"
        s.exr_codec = "ZIP"
        return sc

    def _mesh(self, key: str, mesh, scale_mm_to_m=True, flip=False):
        if key in self._mesh_cache:
            return self._mesh_cache[key]
        bpy = self.bpy
        me = bpy.data.meshes.new(key)
        v = np.asarray(mesh.vertices, float) * (M_PER_MM if scale_mm_to_m else 1.0)
        f = np.asarray(mesh.faces, np.int64)
        if flip:
            f = f[:, ::-1]
        me.vertices.add(len(v))
        me.vertices.foreach_set("co", v.ravel().astype(np.float32))
        me.loops.add(f.size)
        me.loops.foreach_set("vertex_index", f.ravel().astype(np.int32))
        me.polygons.add(len(f))
        me.polygons.foreach_set("loop_start", np.arange(0, f.size, 3, dtype=np.int32))
        me.polygons.foreach_set("use_smooth", np.ones(len(f), bool))
        me.update()
        me.validate()
        if mesh.colors is not None:
            attr = me.color_attributes.new(name="Col", type="BYTE_COLOR", domain="POINT")
            rgba = np.hstack([mesh.colors / 255.0, np.ones((len(v), 1))]).astype(np.float32)
            attr.data.foreach_set("color_srgb", rgba.ravel()) if hasattr(attr.data[0], "color_srgb") else \
                attr.data.foreach_set("color", rgba.ravel())
        self._mesh_cache[key] = me
        return me

    def _object(self, name, me, matrix, pass_index, material):
        bpy = self.bpy
        ob = bpy.data.objects.new(name, me)
        bpy.context.scene.collection.objects.link(ob)
        ob.matrix_world = matrix
        ob.pass_index = int(pass_index)
        ob.active_material = material
        return ob

    # ------------------------------------------------------------------ build + render
    def build(self, spec: SceneSpec, assets) -> None:
        bpy = self.bpy
        sc = self._reset()
        self._view_no = -1
        for i, f in enumerate(spec["fruits"]):
            shape = assets.models[f["obj_id"]]
            me = self._mesh(shape.name, shape.mesh)
            self._object(f"fruit_{i:03d}", me, _matrix(f["R"], f["t"]), fruit_index(i),
                         materials.peel(bpy, f"peel_{i}", f["appearance"]))
        leaf_mat, bark_mat = materials.leaf(bpy, "leaf"), materials.plain(bpy, "bark", 0.8)
        veg: dict = {}  # generated occluders (orchard): one material per kind
        for j, o in enumerate(spec["occluders"]):
            if vegetation.instanced(o):  # a tree's leaves as instances of a few blade meshes
                vegetation.leaf_instancer(bpy, f"{o['kind']}_{j:03d}", *assets.leaf_instances(o), OCCLUDER_ID0 + j,
                                          vegetation.for_kind(bpy, o["kind"], veg, instanced=True),
                                          _matrix(o["R"], o["t"], o["scale"]), self._mesh, M_PER_MM)
                continue
            shape = assets.occluder_shape(o)
            me = self._mesh(f"{o['kind']}_{o['mesh']}", shape.mesh)
            mat = vegetation.for_kind(bpy, o["kind"], veg) or (leaf_mat if o["kind"] == "leaf" else bark_mat)
            self._object(f"{o['kind']}_{j:03d}", me, _matrix(o["R"], o["t"], o["scale"]), OCCLUDER_ID0 + j, mat)
        bg = spec["background"]
        world.world(bpy, spec["lights"], bg)
        if bg["kind"] != "sky":
            import trimesh

            from hwangmod.bop.ply import MeshData

            ico = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
            dome = MeshData(np.asarray(ico.vertices) * bg["radius_mm"], np.asarray(ico.faces), None)
            me = self._mesh("dome", dome, flip=True)
            ob = self._object("dome", me, _matrix(np.eye(3), bg["centre"]), DOME_ID, materials.background(bpy, bg))
            ob.visible_shadow = False
        world.lamps(bpy, spec["lights"], _matrix)
        cam = bpy.data.cameras.new("camera")
        im = spec["image"]
        p = blender_camera_params(im["K"], im["width"], im["height"])
        cam.sensor_fit = p["sensor_fit"]
        cam.sensor_width = p["sensor_width"]
        cam.lens = p["lens"]
        cam.shift_x, cam.shift_y = p["shift_x"], p["shift_y"]
        cam.clip_start, cam.clip_end = 0.01, 100.0
        sc.render.pixel_aspect_x, sc.render.pixel_aspect_y = p["pixel_aspect_x"], p["pixel_aspect_y"]
        self.cam = bpy.data.objects.new("camera", cam)
        sc.collection.objects.link(self.cam)
        sc.camera = self.cam

    def close(self) -> None:
        self._tmp.cleanup()

    def render_view(self, view: View) -> Passes:
        """Render one view -> passes (see :func:`hwangmod.render.exr.read_passes`)."""
        from mathutils import Matrix

        sc = self.bpy.context.scene
        M = blender_matrix_world(view["R_w2c"], np.asarray(view["t_w2c"], float))
        M[:3, 3] *= M_PER_MM
        self.cam.matrix_world = Matrix(M.tolist())
        sc.cycles.seed = int(view["cycles_seed"])
        self._view_no += 1
        passes = self._render(RGB)
        if self.label_pass:  # the labels of a pixel-centre render, the RGB of the filtered one
            t = time.perf_counter()
            labels = self._render(LABELS)
            self.label_seconds += time.perf_counter() - t
            passes = dict(passes, depth_mm=labels["depth_mm"], index=labels["index"])
        return passes

    def _render(self, which: str) -> dict:
        if self.label_pass:
            self._settings(which)
        path = Path(self._tmp.name) / f"{which}.exr"
        self.bpy.context.scene.render.filepath = str(path)
        hook = self.on_progress if which == RGB else None
        with _quiet_stdout(), _render_stats(self.bpy, hook, self._view_no, self.bpy.context.scene.cycles.samples):
            self.bpy.ops.render.render(write_still=True)
        return read_passes(path)


SAMPLE_RE = re.compile(r"\bSample (\d+)/(\d+)")


@contextmanager
def _render_stats(bpy, hook, view: int, samples: int):
    """Report one render's progress to ``hook(view, samples_done, samples_total, status)`` (nothing when
    ``hook`` is None). Source: ``bpy.app.handlers.render_stats``, which Cycles (bpy 5.0.1, background)
    calls with each status line, "Mem: 12M | Updating Scene BVH | Building BVH" while it syncs and builds,
    then "Remaining: 00:41.2 | Mem: 90M | Sample 17/64" while it samples, "... | Finished" at the end;
    ``status`` is the line without its "Remaining"/"Mem" fields. In background mode Cycles updates its
    status rarely (after the first sample, then every ~30 s of sampling, then at the last sample), so
    expect few sample updates per image. The handler only reads: the rendered pixels do not change."""
    if hook is None:
        yield
        return
    last = [0]

    def on_stats(text, *_):
        parts = [x.strip() for x in str(text).split("|")]
        status = " | ".join(x for x in parts if not x.startswith(("Mem:", "Remaining:", "Time:"))) or parts[-1]
        m = SAMPLE_RE.search(str(text))
        if m:
            last[0] = int(m.group(1))
        hook(view, last[0], int(m.group(2)) if m else samples, status)

    handlers = bpy.app.handlers.render_stats
    handlers.append(on_stats)
    try:
        yield
    finally:
        if on_stats in handlers:
            handlers.remove(on_stats)


class _quiet_stdout:
    """Silence Blender's per-frame log lines (it writes to the C-level stdout)."""

    def __enter__(self):
        import sys

        sys.stdout.flush()
        self.saved = os.dup(1)
        self.null = os.open(os.devnull, os.O_WRONLY)
        os.dup2(self.null, 1)

    def __exit__(self, *exc):
        os.dup2(self.saved, 1)
        os.close(self.saved)
        os.close(self.null)
