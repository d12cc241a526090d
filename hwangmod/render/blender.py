"""Build a Blender scene from a SceneSpec and render every view (Cycles, CPU, persistent data).

Units: the spec is in mm; Blender works in metres — :data:`hwangmod.geometry.M_PER_MM` converts, here
only. Mesh data is scaled to metres once, so object matrices carry no scale for fruit (BOP poses stay pure
rotations). Index pass: the ids of :mod:`hwangmod.scene.spec` (fruit ``FRUIT_ID0 + gt_id``, occluders
``OCCLUDER_ID0 + j``, dome ``DOME_ID``, sky 0). Reads only the spec (never the sampler) and the meshes.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np

from hwangmod.errors import require
from hwangmod.geometry import M_PER_MM, blender_camera_params, blender_matrix_world
from hwangmod.index_pass import DOME_ID, OCCLUDER_ID0, fruit_index
from hwangmod.render.exr import read_passes
from hwangmod.scene.spec import SceneSpec, View


def _bpy():
    import sys

    if "bpy" not in sys.modules and "pymeshlab" in sys.modules:
        try:
            import bpy  # noqa: F401
        except ImportError:
            from hwangmod.errors import HwangmodError

            raise HwangmodError("bpy cannot be imported after pymeshlab in one process (both bundle Embree): "
                                "import bpy first, or run mesh preparation and rendering separately") from None
    return require("bpy", "render")


def _matrix(R, t_mm, scale=1.0):
    from mathutils import Matrix

    M = np.eye(4)
    M[:3, :3] = np.asarray(R, float) * scale
    M[:3, 3] = np.asarray(t_mm, float) * M_PER_MM
    return Matrix(M.tolist())


class BlenderRenderer:
    """One per process: ``render_scene(spec, assets)`` builds the scene and yields each view's passes."""

    def __init__(self, render_cfg: dict):
        self.cfg = render_cfg
        self.bpy = _bpy()
        self._mesh_cache: dict[str, object] = {}
        self._tmp = tempfile.TemporaryDirectory(prefix="hwangmod-exr-")

    # ------------------------------------------------------------------ setup
    def _reset(self):
        bpy = self.bpy
        bpy.ops.wm.read_factory_settings(use_empty=True)
        self._mesh_cache.clear()
        sc = bpy.context.scene
        cfg = self.cfg
        sc.render.engine = "CYCLES"
        sc.cycles.device = "CPU"
        sc.cycles.samples = cfg["samples"]
        sc.cycles.use_adaptive_sampling = cfg["adaptive_threshold"] > 0
        if cfg["adaptive_threshold"] > 0:
            sc.cycles.adaptive_threshold = cfg["adaptive_threshold"]
        sc.cycles.use_denoising = cfg["denoiser"] == "oidn"
        if cfg["denoiser"] == "oidn":
            sc.cycles.denoiser = "OPENIMAGEDENOISE"
        sc.cycles.max_bounces = cfg["light_bounces"]
        sc.cycles.filter_width = cfg["filter_width"]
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

    # ------------------------------------------------------------------ materials
    def _nodes(self, name):
        mat = self.bpy.data.materials.new(name)
        mat.use_nodes = True
        nt = mat.node_tree
        for n in list(nt.nodes):
            nt.nodes.remove(n)
        out = nt.nodes.new("ShaderNodeOutputMaterial")
        return mat, nt, out

    def _peel(self, name, app):
        mat, nt, out = self._nodes(name)
        attr = nt.nodes.new("ShaderNodeVertexColor")
        attr.layer_name = "Col"
        hsv = nt.nodes.new("ShaderNodeHueSaturation")
        hsv.inputs["Hue"].default_value = 0.5 + app["hue_shift"]
        hsv.inputs["Value"].default_value = app["value_scale"]
        bsdf = nt.nodes.new("ShaderNodeBsdfPrincipled")
        bsdf.inputs["Roughness"].default_value = app["roughness"]
        noise = nt.nodes.new("ShaderNodeTexNoise")
        noise.inputs["Scale"].default_value = 900.0
        bump = nt.nodes.new("ShaderNodeBump")
        bump.inputs["Strength"].default_value = app["bump"]
        bump.inputs["Distance"].default_value = 0.0004
        nt.links.new(attr.outputs["Color"], hsv.inputs["Color"])
        nt.links.new(hsv.outputs["Color"], bsdf.inputs["Base Color"])
        nt.links.new(noise.outputs["Fac"], bump.inputs["Height"])
        nt.links.new(bump.outputs["Normal"], bsdf.inputs["Normal"])
        nt.links.new(bsdf.outputs["BSDF"], out.inputs["Surface"])
        return mat

    def _leaf(self, name):
        mat, nt, out = self._nodes(name)
        attr = nt.nodes.new("ShaderNodeVertexColor")
        attr.layer_name = "Col"
        bsdf = nt.nodes.new("ShaderNodeBsdfPrincipled")
        bsdf.inputs["Roughness"].default_value = 0.45
        tr = nt.nodes.new("ShaderNodeBsdfTranslucent")
        mix = nt.nodes.new("ShaderNodeMixShader")
        mix.inputs["Fac"].default_value = 0.25
        nt.links.new(attr.outputs["Color"], bsdf.inputs["Base Color"])
        nt.links.new(attr.outputs["Color"], tr.inputs["Color"])
        nt.links.new(bsdf.outputs["BSDF"], mix.inputs[1])
        nt.links.new(tr.outputs["BSDF"], mix.inputs[2])
        nt.links.new(mix.outputs["Shader"], out.inputs["Surface"])
        return mat

    def _plain(self, name, roughness=0.7):
        mat, nt, out = self._nodes(name)
        attr = nt.nodes.new("ShaderNodeVertexColor")
        attr.layer_name = "Col"
        bsdf = nt.nodes.new("ShaderNodeBsdfPrincipled")
        bsdf.inputs["Roughness"].default_value = roughness
        nt.links.new(attr.outputs["Color"], bsdf.inputs["Base Color"])
        nt.links.new(bsdf.outputs["BSDF"], out.inputs["Surface"])
        return mat

    def _background(self, bg):
        mat, nt, out = self._nodes("background")
        pal = {"foliage": ([0.05, 0.16, 0.03], [0.22, 0.3, 0.08]), "soil": ([0.16, 0.1, 0.05], [0.35, 0.27, 0.17])}
        a, b = pal.get(bg["kind"], pal["foliage"])
        ca = np.clip(np.asarray(a) * (0.6 + 0.8 * np.asarray(bg["color_a"])), 0, 1)
        cb = np.clip(np.asarray(b) * (0.6 + 0.8 * np.asarray(bg["color_b"])), 0, 1)
        emit = nt.nodes.new("ShaderNodeEmission")
        emit.inputs["Strength"].default_value = 1.0
        if bg.get("image"):
            tex = nt.nodes.new("ShaderNodeTexImage")
            tex.image = self.bpy.data.images.load(bg["image"])
            nt.links.new(tex.outputs["Color"], emit.inputs["Color"])
        else:
            noise = nt.nodes.new("ShaderNodeTexVoronoi") if bg["kind"] == "foliage" else nt.nodes.new("ShaderNodeTexNoise")
            noise.inputs["Scale"].default_value = bg["noise_scale"]
            ramp = nt.nodes.new("ShaderNodeValToRGB")
            ramp.color_ramp.elements[0].color = (*ca, 1.0)
            ramp.color_ramp.elements[1].color = (*cb, 1.0)
            out_name = "Distance" if bg["kind"] == "foliage" else "Fac"
            nt.links.new(noise.outputs[out_name], ramp.inputs["Fac"])
            nt.links.new(ramp.outputs["Color"], emit.inputs["Color"])
        nt.links.new(emit.outputs["Emission"], out.inputs["Surface"])
        return mat

    def _world(self, lights, bg):
        bpy = self.bpy
        w = bpy.data.worlds.new("world")
        bpy.context.scene.world = w
        w.use_nodes = True
        nt = w.node_tree
        back = nt.nodes.get("Background") or nt.nodes.new("ShaderNodeBackground")
        back.inputs["Color"].default_value = (0.45, 0.62, 0.9, 1.0)
        back.inputs["Strength"].default_value = lights["sky_strength"]
        out = nt.nodes.get("World Output") or nt.nodes.new("ShaderNodeOutputWorld")
        nt.links.new(back.outputs["Background"], out.inputs["Surface"])

    # ------------------------------------------------------------------ build + render
    def build(self, spec: SceneSpec, assets) -> None:
        bpy = self.bpy
        sc = self._reset()
        for i, f in enumerate(spec["fruits"]):
            shape = assets.models[f["obj_id"]]
            me = self._mesh(shape.name, shape.mesh)
            self._object(f"fruit_{i:03d}", me, _matrix(f["R"], f["t"]), fruit_index(i), self._peel(f"peel_{i}", f["appearance"]))
        leaf_mat, bark_mat = self._leaf("leaf"), self._plain("bark", 0.8)
        for j, o in enumerate(spec["occluders"]):
            shape = assets.occluder(o["kind"], o["mesh"])
            me = self._mesh(f"{o['kind']}_{o['mesh']}", shape.mesh)
            mat = leaf_mat if o["kind"] == "leaf" else bark_mat
            self._object(f"{o['kind']}_{j:03d}", me, _matrix(o["R"], o["t"], o["scale"]), OCCLUDER_ID0 + j, mat)
        bg = spec["background"]
        self._world(spec["lights"], bg)
        if bg["kind"] != "sky":
            import trimesh

            from hwangmod.bop.ply import MeshData

            ico = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
            dome = MeshData(np.asarray(ico.vertices) * bg["radius_mm"], np.asarray(ico.faces), None)
            me = self._mesh("dome", dome, flip=True)
            ob = self._object("dome", me, _matrix(np.eye(3), bg["centre"]), DOME_ID, self._background(bg))
            ob.visible_shadow = False
        sun = spec["lights"]["sun"]
        ld = bpy.data.lights.new("sun", type="SUN")
        ld.energy = sun["strength"]
        ld.color = sun["color"]
        ld.angle = np.radians(0.53)
        ob = bpy.data.objects.new("sun", ld)
        sc.collection.objects.link(ob)
        el, az = np.radians(sun["elevation_deg"]), np.radians(sun["azimuth_deg"])
        z = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])  # towards the sun
        x = np.cross([0, 0, 1.0], z) if abs(z[2]) < 0.999 else np.array([1.0, 0, 0])
        x /= np.linalg.norm(x)
        ob.matrix_world = _matrix(np.stack([x, np.cross(z, x), z], 1), [0, 0, 0])
        for k, p in enumerate(spec["lights"]["points"]):
            lp = bpy.data.lights.new(f"point_{k}", type="POINT")
            lp.energy = p["strength_w"]
            lp.color = p["color"]
            lp.shadow_soft_size = 0.05
            obp = bpy.data.objects.new(f"point_{k}", lp)
            sc.collection.objects.link(obp)
            obp.matrix_world = _matrix(np.eye(3), p["t"])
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

    def render_view(self, view: View) -> dict:
        """Render one view -> passes (see :func:`hwangmod.render.exr.read_passes`)."""
        from mathutils import Matrix

        bpy = self.bpy
        sc = bpy.context.scene
        M = blender_matrix_world(view["R_w2c"], np.asarray(view["t_w2c"], float))
        M[:3, 3] *= M_PER_MM
        self.cam.matrix_world = Matrix(M.tolist())
        sc.cycles.seed = int(view["cycles_seed"])
        path = Path(self._tmp.name) / "view.exr"
        sc.render.filepath = str(path)
        with _quiet_stdout():
            bpy.ops.render.render(write_still=True)
        return read_passes(path)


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
