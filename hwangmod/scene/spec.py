"""The SceneSpec: the typed contract between the sampler (which writes it) and the renderers (which execute it).

A SceneSpec is plain data: dicts, lists, numbers and numpy arrays, saved as JSON in each scene folder
(``layout.SCENE_SPEC``) by :func:`save_spec` and read back, arrays restored, by :func:`load_spec`. The
TypedDicts below document its keys; they are the dicts themselves, so the JSON stays exactly what it was.

Conventions: lengths in mm, world frame Z up; rotations are 3x3 (row-major when flattened to lists);
fruit and occluder poses are model -> world (``R``, ``t``: x_world = R @ (scale * x_model) + t); views are
OpenCV world -> camera extrinsics (``R_w2c``, ``t_w2c``; x right, y down, z forward); ``K`` is the OpenCV
intrinsic matrix in pixels with pixel i centred at u = i.

Index-pass ids (the instance image every renderer produces): 0 = sky / nothing, fruit with gt_id g =
``FRUIT_ID0 + g``, occluder j (``spec["occluders"][j]``) = ``OCCLUDER_ID0 + j``, background dome = ``DOME_ID``.

:class:`Passes` is what a renderer returns for one view (:class:`RunnerPasses` with what the runner
adds), :class:`Engine` the interface every renderer implements (build a spec, render its views, close; its device and label-render seconds).

:class:`SamplingInputs` is what the sampler needs from a job (the job spec produces it with
``JobSpec.sampling()``); the sampler reads nothing else from the job.

This module may import numpy, hwangmod.core.geometry and hwangmod.bop (JSON I/O); no bpy, no sampler.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, NotRequired, Protocol, TypedDict, runtime_checkable

import numpy as np

from hwangmod.bop.jsonio import load_json, save_json, to_plain
from hwangmod.core.geometry import model_to_camera, transform
from hwangmod.scene.index_pass import DOME_ID, FRUIT_ID0, OCCLUDER_ID0, SKY_ID, fruit_index  # noqa: F401 (the spec's ids)

SPEC_VERSION = 1


class Appearance(TypedDict, total=False):
    """Peel appearance of one fruit: hue shift (fraction of the hue circle), value multiplier, BSDF roughness
    0..1, bump strength 0..1; then (hwangmod.scene.fruit, ``fruit_variety`` stream; absent in older specs)
    the ripeness index 0..1 that sets the peel's hue (0 green .. 1 orange, written to scene_gt as
    ``"ripeness"``), a texture seed, the oil-gland spacing (mm), blemish coverage 0..1, wind-scar and
    sooty-mould strengths 0..1 (0 = none), the calyx radius (mm) and the model's mean vertex-colour value
    0..1 (the reference the ripeness brightness is scaled from). None of them changes geometry."""

    hue_shift: float
    value_scale: float
    roughness: float
    bump: float
    ripeness: float
    peel_seed: float
    gland_mm: float
    blemish: float
    wind_scar: float
    sooty_mould: float
    calyx_mm: float
    model_value: float


class Fruit(TypedDict):
    """One target instance, in gt_id order. ``model`` is its model file name in the job's models folder."""

    obj_id: int
    model: str
    R: np.ndarray  # (3, 3) model -> world rotation
    t: np.ndarray  # (3,) mm, model origin in the world
    appearance: Appearance


class TreeGenerator(TypedDict):
    """A procedural citrus tree part (:mod:`hwangmod.scene.tree`), tree-local mm, Z up, trunk base at 0."""

    kind: Literal["citrus_tree"]
    part: Literal["wood", "leaves"]
    version: int  # tree.TREE_VERSION
    seed: int
    params: dict  # height_mm, trunk_height_mm, trunk_radius_mm, scaffolds, crown_ratio, leaf_* ... (scalars)
    lod: float  # 1 = full detail; < 1: that fraction of leaves, no twig tubes (neighbour trees)
    peduncles: list[list[float]]  # fruit stems added to the wood: [x0, y0, z0, x1, y1, z1, radius_mm]
    drop_leaves: list[int]  # indices of leaves left out (they would touch a fruit)


class GroundGenerator(TypedDict):
    """The procedural ground (:mod:`hwangmod.scene.ground`)."""

    kind: Literal["ground"]
    seed: int
    extent_mm: list[float]  # [x0, x1, y0, y1] of the grid, occluder frame
    cell_mm: float
    relief_mm: float


class Occluder(TypedDict):
    """An object without ground truth that hides fruit. ``kind`` leaf | branch: a mesh file of the job's
    occluders folder, ``mesh`` its name (file stem). Generated kinds carry a ``generator`` from which
    ``SceneAssets.occluder_shape`` regenerates the mesh (``mesh`` is then just a unique label):
    ``tree_wood`` / ``tree_leaves`` (one entry each per tree: wood incl. peduncles, all leaves merged;
    ``neighbour_wood`` / ``neighbour_leaves`` for the cheaper trees around it) and ``ground``."""

    kind: Literal["leaf", "branch", "tree_wood", "tree_leaves", "neighbour_wood", "neighbour_leaves", "ground"]
    mesh: str
    R: np.ndarray  # (3, 3) model -> world rotation
    t: np.ndarray  # (3,) mm
    scale: float  # uniform scale applied to the mesh before R, t
    generator: NotRequired[TreeGenerator | GroundGenerator]


class Sun(TypedDict):
    elevation_deg: float  # above the horizon
    azimuth_deg: float  # from world +X towards +Y
    strength: float  # Blender sun strength (W/m^2)
    temperature_k: float
    color: list[float]  # linear RGB 0..1 of temperature_k


class PointLight(TypedDict):
    t: np.ndarray  # (3,) mm, world
    strength_w: float  # watts
    color: list[float]  # RGB 0..1


class Sky(TypedDict, total=False):
    """``lights.sky``: the world of one scene (absent = the uniform sky, exposure 0). Times are local solar
    time in hours; compass azimuths from north, clockwise seen from above; world azimuths from +X to +Y."""

    model: str  # "uniform" | "physical" | "overcast" | "hdri"
    exposure_ev: float  # film exposure in stops: the linear image scales by 2**exposure_ev
    time_of_day_h: float  # physical/overcast: the sun's time; sun.elevation_deg/azimuth_deg follow from it
    day_of_year: int  # physical/overcast, 1..366
    latitude_deg: float  # physical/overcast
    north_azimuth_deg: float  # physical/overcast: world azimuth of north (the orchard's orientation)
    sun_compass_azimuth_deg: float  # physical/overcast: the sun's compass azimuth
    aerosol_density: float  # physical: Blender sky texture haze
    sun_angle_deg: float  # overcast: the sun lamp's angular diameter (else 0.53)
    hdri: str  # hdri: the environment map's absolute path
    rotation_deg: float  # hdri: the map's rotation about world +Z (world azimuth = map azimuth - rotation)


class Lights(TypedDict):
    sun: Sun  # physical: strength scaled by air mass, temperature lowered below 30 deg; hdri: strength 0, no lamp
    sky_strength: float  # world background strength (physical: of the normalised sky texture; hdri: of the map)
    points: list[PointLight]
    sky: NotRequired[Sky]  # only when the preset's [lights] asks for more than the uniform sky at exposure 0


class Background(TypedDict):
    """A dome around the scene (``kind`` foliage | soil | image) or none (``sky``)."""

    kind: str
    centre: np.ndarray  # (3,) mm, world
    radius_mm: float
    color_a: np.ndarray  # (3,) 0..1, palette modulation
    color_b: np.ndarray  # (3,) 0..1
    noise_scale: float  # texture frequency (Blender noise/voronoi scale)
    image: str  # background image path, "" for a procedural texture


class View(TypedDict):
    """One image (im_id order): the camera pose, Cycles' seed for it and, when the job has camera effects
    on, the effect parameters drawn for the image (:func:`hwangmod.sensor.effects.sample_effects`: e.g.
    ``exposure_ev``, ``wb_gains`` [R, G, B], ``vignetting_corner``, ``full_well_e``/``read_noise_e`` (electrons),
    ``noise_seed``, ``dof`` {focal_length_mm, f_number, focus_mm}, ``shutter`` (fraction of the frame
    interval), ``jpeg_quality``); written by the runner after rendering, absent when every effect is off."""

    R_w2c: np.ndarray  # (3, 3) world -> camera (OpenCV)
    t_w2c: np.ndarray  # (3,) mm
    cycles_seed: int
    effects: NotRequired[dict]


class ImageSpec(TypedDict):
    width: int  # px
    height: int  # px
    K: np.ndarray  # (3, 3) OpenCV intrinsics, px


class Sequence(TypedDict):
    """Present only for a sequence scene: the views are consecutive frames of one camera trajectory."""

    trajectory: Literal["approach", "row"]
    frames: int


class SceneSpec(TypedDict):
    version: int  # SPEC_VERSION
    scene_index: int
    job_seed: int
    preset: str  # the scene preset's name
    image: ImageSpec
    fruits: list[Fruit]
    occluders: list[Occluder]
    lights: Lights
    background: Background
    views: list[View]
    sequence: NotRequired[Sequence]


class Passes(TypedDict):
    """What an :class:`Engine` renders for one view (image size H x W of the spec's ``image``): every
    engine returns these four keys. The runner adds the :class:`RunnerPasses` keys and drops
    ``rgb_linear`` once the camera effects have used it (3.7 MB a 640x480 view)."""

    rgb: np.ndarray  # (H, W, 3) uint8 sRGB: what rgb/ stores (after the camera effects, when on)
    rgb_linear: np.ndarray  # (H, W, 3) float32 linear 0..1, the same image before the sRGB encoding
    depth_mm: np.ndarray  # (H, W) float64 planar depth (camera z) in mm at pixel centres, 0 = no surface
    index: np.ndarray  # (H, W) int32 index-pass ids at pixel centres (SKY_ID, fruit_index(g), OCCLUDER_ID0 + j ...)


class RunnerPasses(Passes, total=False):
    """A view's passes as the annotator and writer get them (``total=False``: these keys only when on)."""

    depth_noisy_mm: np.ndarray  # (H, W) float64 mm, the depth sensor model ([depth_noise])
    jpeg_quality: int | None  # the camera effects' JPEG quality for this image ([effects] jpeg)


@runtime_checkable
class Engine(Protocol):
    """A renderer of SceneSpecs, one per process (``hwangmod.render.create_engine`` makes the job's):

    * ``build(spec, assets)`` prepares one scene (``assets``: a SceneAssets giving ``models[obj_id].mesh``
      and ``occluder_shape(o)``); then ``render_view(view)`` renders each of ``spec["views"]`` in turn, with
      the spec's K and image size, and returns its :class:`Passes`; ``close()`` frees what the engine holds
      (temporary files), after which it is not used again.
    * What it reports: ``device`` — where it renders, for the summary line ("CPU", "OPTIX (NVIDIA H100 …)";
      "" for an engine with nothing to say, until its first ``build``); ``label_seconds`` — seconds spent so
      far in a separate label render (Cycles with an RGB filter wider than the label filter; else 0.0),
      which the runner books as its own stage, apart from the RGB render.

    Passes follow the spec's conventions: OpenCV pixel centres, planar depth, the index-pass ids above.
    Only ``render/`` implements engines; they read the spec, never the sampler."""

    device: str
    label_seconds: float

    def build(self, spec: SceneSpec, assets) -> None: ...

    def render_view(self, view: View) -> Passes: ...

    def close(self) -> None: ...


@dataclass(frozen=True, eq=False)
class SamplingInputs:
    """Everything the sampler takes from a job, besides the scene preset and the meshes.

    ``seed``: the job seed (each scene's generator derives from it and the scene index); ``views``: images per
    scene; ``width``/``height``: px; ``K``: (3, 3) OpenCV intrinsics, px; ``sequence``: the job's
    ``[sequence]`` settings (trajectory, start_mm, end_mm, length_mm, elevation_deg) when sequences are
    enabled, else None.
    """

    seed: int
    views: int
    width: int
    height: int
    K: np.ndarray
    sequence: dict | None = None


def posed_meshes(fruits, occluders, assets, R_w2c, t_w2c):
    """The scene's meshes in one camera's frame (mm): ([(verts (N, 3), faces (F, 3))], [index-pass id]).

    ``assets`` provides ``models[obj_id].mesh`` and ``occluder_shape(o).mesh`` (a SceneAssets)."""
    meshes, ids = [], []
    for i, f in enumerate(fruits):
        m = assets.models[f["obj_id"]].mesh
        meshes.append((transform(*model_to_camera(R_w2c, t_w2c, f["R"], f["t"]), m.vertices), m.faces))
        ids.append(fruit_index(i))
    for j, o in enumerate(occluders):
        m = assets.occluder_shape(o).mesh
        meshes.append((transform(*model_to_camera(R_w2c, t_w2c, o["R"], o["t"]), m.vertices * o["scale"]), m.faces))
        ids.append(OCCLUDER_ID0 + j)
    return meshes, ids


# ---------------------------------------------------------------- JSON I/O

_ARRAYS = {"R": (3, 3), "t": (3,), "R_w2c": (3, 3), "t_w2c": (3,), "K": (3, 3), "centre": (3,)}


def spec_to_plain(spec: SceneSpec) -> dict:
    """The JSON form: arrays as nested lists, numpy scalars as Python numbers."""
    return to_plain(spec)


def _arrays(obj):
    if isinstance(obj, dict):
        return {k: (np.asarray(v, float).reshape(_ARRAYS[k]) if k in _ARRAYS else _arrays(v)) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_arrays(v) for v in obj]
    return obj


def save_spec(path, spec: SceneSpec) -> None:
    save_json(path, spec_to_plain(spec))


def load_spec(path) -> SceneSpec:
    """A saved spec with its poses, centres and K as numpy arrays again (color_a/color_b stay lists)."""
    return _arrays(load_json(path))
