"""Object classes: which obj_id is "ripe" (harvestable, the paper's "red") and which "unripe" ("green"),
or, in any other dataset, whatever its classes.json names.

A dataset (or a job's models folder) may carry ``classes.json`` mapping every obj_id to its class, e.g.
``{"1": "ripe", "2": "unripe", "3": "ripe", ...}`` for several model sizes per class, or any names
(``{"1": "lemon", "2": "lemon", "3": "leaf_marker"}``; :func:`valid_class_name` says which). Without one the
default holds: obj_id 1 = ripe, obj_id 2 = unripe. The paper's class index is the class's position in
:data:`CLASS_ORDER` (ripe 0, unripe 1), which equals ``obj_id - 1`` for the default map; classes outside it
have no paper index (-1) and are listed after the citrus ones by their smallest obj_id (:meth:`ClassMap.names`).
The renderer draws only the citrus classes (a preset's ``[fruit] classes``); a models folder's other
classes are simply not rendered.

Every command reads classes through :func:`hwangmod.bop.dataset.load_classes`, which returns a
:class:`ClassMap` (this module only knows the rules, not the file system). Leaves and branches are
occluders, never targets.

Ripeness: each rendered fruit carries a continuous ripeness index r in [0, 1] (scene_gt key
``"ripeness"``); its class is "ripe" exactly when r >= the preset's ``ripeness_threshold``
(:data:`DEFAULT_RIPENESS_THRESHOLD` by default).
"""

from __future__ import annotations

from collections.abc import Mapping

RIPE = 1
UNRIPE = 2
CLASS_ORDER = ("ripe", "unripe")  # class index = position here
CLASS_NAMES = {RIPE: "ripe", UNRIPE: "unripe"}  # the default map
NAME_TO_OBJ_ID = {v: k for k, v in CLASS_NAMES.items()}
DEFAULT_RIPENESS_THRESHOLD = 0.5

HARVEST_RANGE_MM = 300.0  # the paper's mode switch: nearest ripe fruit within 30 cm -> harvest mode


class ClassMap(Mapping):
    """{obj_id: class name} (a read-only mapping; iterating it gives the obj_ids in ascending order), so
    a ClassMap can stand wherever a list of obj_ids is expected."""

    def __init__(self, mapping: Mapping, default: bool = False):
        self._m = {int(o): str(c) for o, c in sorted(mapping.items(), key=lambda kv: int(kv[0]))}
        self.is_default = default

    def __getitem__(self, obj_id):
        return self._m[int(obj_id)]

    def __iter__(self):
        return iter(self._m)

    def __len__(self):
        return len(self._m)

    def __repr__(self):
        return f"ClassMap({self._m})"

    def name(self, obj_id: int) -> str:
        """The class of ``obj_id`` (``obj_XXXXXX`` for an obj_id outside the map)."""
        return self._m.get(int(obj_id), f"obj_{int(obj_id):06d}")

    def index(self, obj_id: int) -> int:
        """The paper's 0-based class index (ripe 0, unripe 1); -1 for an obj_id outside the map."""
        c = self._m.get(int(obj_id))
        return CLASS_ORDER.index(c) if c in CLASS_ORDER else -1

    @property
    def is_citrus(self) -> bool:
        """Whether every class is one of :data:`CLASS_ORDER` (ripe / unripe)."""
        return all(c in CLASS_ORDER for c in self._m.values())

    def names(self) -> list[str]:
        """The classes present: those of :data:`CLASS_ORDER` first, in that order, then every other class
        in the order of its smallest obj_id."""
        present = list(dict.fromkeys(self._m.values()))  # obj_id order
        return [c for c in CLASS_ORDER if c in present] + [c for c in present if c not in CLASS_ORDER]

    def obj_ids_of(self, name: str) -> list[int]:
        """The obj_ids of class ``name``, ascending."""
        return [o for o, c in self._m.items() if c == name]

    def restrict(self, obj_ids) -> ClassMap:
        """The map limited to ``obj_ids``."""
        keep = {int(o) for o in obj_ids}
        return ClassMap({o: c for o, c in self._m.items() if o in keep}, self.is_default)

    def to_json(self) -> dict:
        return {str(o): c for o, c in self._m.items()}


DEFAULT_CLASSES = ClassMap(CLASS_NAMES, default=True)


NAME_MAX_CHARS = 64


def valid_class_name(v) -> str | None:
    """Why ``v`` cannot name a class, or None: a class name is a string of 1 to :data:`NAME_MAX_CHARS`
    printable characters without white space, ``:`` or ``,`` (valid_poses.txt's header writes
    ``<obj_ids>:<name>`` tokens separated by spaces, the obj_ids by commas)."""
    if not isinstance(v, str):
        return f"class must be a string, got {type(v).__name__} {v!r}"
    if not 1 <= len(v) <= NAME_MAX_CHARS:
        return f"class {v!r} must have 1 to {NAME_MAX_CHARS} characters"
    if not v.isprintable() or any(ch.isspace() or ch in ":," for ch in v):
        return f"class {v!r} may not contain white space, ':' or ','"
    return None


def parse_classes(content) -> ClassMap:
    """A ClassMap from the loaded JSON of a classes.json; ValueError (message) when it is not
    ``{"<obj_id>": "<class>", ...}`` with at least one entry, obj_ids >= 1 and class names that
    :func:`valid_class_name` accepts (any names: "ripe", "unripe", "lemon", "leaf_marker", ...)."""
    if not isinstance(content, dict) or not content:
        raise ValueError('expected a non-empty object {"<obj_id>": "<class>"}')
    out = {}
    for k, v in content.items():
        try:
            o = int(k)
        except (TypeError, ValueError):
            raise ValueError(f"key {k!r} is not an obj_id") from None
        if o < 1:
            raise ValueError(f"obj_id {o} must be >= 1")
        why = valid_class_name(v)
        if why:
            raise ValueError(f"obj_id {o}: {why}")
        out[o] = v
    return ClassMap(out)


def as_class_map(obj_ids) -> ClassMap:
    """``obj_ids`` as a ClassMap: a ClassMap as it is, a plain list of obj_ids with the default names."""
    if isinstance(obj_ids, ClassMap):
        return obj_ids
    return ClassMap({int(o): class_name(o) for o in obj_ids}, default=True)


def class_name(obj_id: int, classes: ClassMap | None = None) -> str:
    """The class of ``obj_id`` under ``classes`` (default map when None)."""
    if classes is not None:
        return classes.name(obj_id)
    return CLASS_NAMES.get(int(obj_id), f"obj_{int(obj_id):06d}")


def class_index(obj_id: int, classes: ClassMap | None = None) -> int:
    """The paper's 0-based class index (ripe 0, unripe 1) under ``classes`` (default map when None); -1 for
    a class outside :data:`CLASS_ORDER`."""
    return (DEFAULT_CLASSES if classes is None else classes).index(obj_id)


def class_obj_ids(classes: ClassMap | None = None) -> list[int]:
    """Per class index (ripe 0, unripe 1), the obj_id a class-level prediction is reported as: the class's
    smallest obj_id (the unscaled model in meshes/sizes); 0 for a class without models."""
    cm = DEFAULT_CLASSES if classes is None else classes
    return [min(cm.obj_ids_of(c), default=0) for c in CLASS_ORDER]


def ripeness_class(r: float, threshold: float = DEFAULT_RIPENESS_THRESHOLD) -> str:
    """The class a ripeness index implies: "ripe" when r >= threshold."""
    return "ripe" if float(r) >= threshold else "unripe"
