"""The offline object library: catalogue loading, mesh files on disk, and the YCB hook.

Units: lengths in **metres**, masses in **kg**, colours as rgba in [0, 1].

* ``load_catalogue("procedural")`` reads ``catalogue.json`` (shipped with the package) and
  returns a :class:`Catalogue` of :class:`ObjectSpec`; geometry is procedural (see
  :mod:`graspenvs.objects.shapes`).
* :func:`mesh_paths` writes (once) and returns the visual OBJ and one OBJ per convex collision
  part, in ``${GRASPENVS_CACHE:-~/.cache/graspenvs}/meshes/v{version}/{id}-{hash}/``. The hash is
  taken over the geometry dict and the generator version, so an edited catalogue entry gets a new
  folder. Files are written atomically (temporary file + ``os.replace``).
* ``load_catalogue("ycb")`` uses ManiSkill's local YCB assets (never downloads anything) with the
  shipped attribute table ``ycb_attributes.json`` (labels, categories, colours, shapes, functions
  and a seen / unseen split by category, so every instruction template works on YCB).
"""

from __future__ import annotations

import difflib
import hashlib
import json
import os
import re
import tempfile
import warnings
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from graspenvs.objects import shapes

CATALOGUE_FILE = Path(__file__).with_name("catalogue.json")
YCB_ATTRIBUTES_FILE = Path(__file__).with_name("ycb_attributes.json")
OBJECT_SETS = ("procedural", "ycb", "randomised")
SPLITS = ("seen", "unseen", "val")
# Which objects' ``split`` a scene of each split draws from: validation scenes mix the seen objects
# with the val stand-ins (graspenvs.objects.validation); never an unseen object.
SPLIT_OBJECTS = {"seen": ("seen",), "unseen": ("unseen",), "val": ("seen", "val"),
                 "val-novel": ("seen", "val")}  # the val scenes in new words (graspenvs.novel_words)
# bump when shapes.py changes the meshes it makes for an unchanged geometry dict
GENERATOR_VERSION = "1"
YCB_DOWNLOAD_HINT = "python -m mani_skill.utils.download_asset ycb"

_REQUIRED = ("id", "split", "label", "category", "general", "colours", "shape", "functions",
             "geometry", "mass", "friction", "rgba")


@dataclass(frozen=True)
class ObjectSpec:
    """One catalogue object.

    Attributes:
        id: unique id, e.g. ``"mug_red"``.
        split: ``"seen"``, ``"unseen"`` or ``"val"`` (a validation stand-in, :mod:`graspenvs.objects.validation`).
        label: instance label for "give me the {label}", e.g. ``"red mug"``.
        category: e.g. ``"mug"``.
        general: general label for "I need a {general}", e.g. ``"cup"``.
        colours: colour words.
        shape: one shape word (``"round"``, ``"cuboid"``, ``"long"`` ...).
        functions: verbs for "get something to {function}".
        geometry: geometry dict (procedural kinds, or ``{"kind": "ycb", "model_id": ..., "scale": s}``).
        mass: kg.
        friction: static = dynamic friction coefficient.
        rgba: base colour, 4 floats in [0, 1].
        size: axis-aligned bounding box extents (x, y, z) in the canonical resting pose, metres.
        object_set: the catalogue the object came from (``"procedural"`` or ``"ycb"``).
    """

    id: str
    split: str
    label: str
    category: str
    general: str
    colours: tuple[str, ...]
    shape: str
    functions: tuple[str, ...]
    geometry: dict[str, Any] = field(hash=False, compare=True)
    mass: float
    friction: float
    rgba: tuple[float, float, float, float]
    size: tuple[float, float, float]
    object_set: str = "procedural"

    @classmethod
    def from_dict(cls, d: dict[str, Any], object_set: str = "procedural") -> ObjectSpec:
        """Build from one catalogue JSON entry (validates the fields; ValueError if malformed)."""
        missing = [k for k in _REQUIRED if k not in d]
        if missing:
            raise ValueError(f"catalogue entry {d.get('id', '?')!r} lacks {missing}")
        if d["split"] not in SPLITS:
            raise ValueError(f"object {d['id']!r}: split must be one of {SPLITS}, not {d['split']!r}")
        rgba = tuple(float(c) for c in d["rgba"])
        if len(rgba) != 4:
            raise ValueError(f"object {d['id']!r}: rgba needs 4 values")
        size = d.get("size")
        if size is None:
            size = tuple(float(x) for x in shapes.extents(shapes.build_parts(d["geometry"])))
        return cls(
            id=str(d["id"]), split=str(d["split"]), label=str(d["label"]), category=str(d["category"]),
            general=str(d["general"]), colours=tuple(str(c) for c in d["colours"]), shape=str(d["shape"]),
            functions=tuple(str(f) for f in d["functions"]), geometry=dict(d["geometry"]),
            mass=float(d["mass"]), friction=float(d["friction"]), rgba=rgba,  # type: ignore[arg-type]
            size=tuple(float(x) for x in size),  # type: ignore[arg-type]
            object_set=object_set,
        )


@dataclass(frozen=True)
class Catalogue:
    """An immutable, ordered set of :class:`ObjectSpec` (catalogue order is file order)."""

    version: str
    objects: tuple[ObjectSpec, ...]
    object_set: str = "procedural"
    _index: dict[str, ObjectSpec] = field(default_factory=dict, repr=False, compare=False, hash=False)

    def __post_init__(self) -> None:
        index: dict[str, ObjectSpec] = {}
        for o in self.objects:
            if o.id in index:
                raise ValueError(f"duplicate object id {o.id!r} in the {self.object_set} catalogue")
            index[o.id] = o
        object.__setattr__(self, "_index", index)

    def __len__(self) -> int:
        return len(self.objects)

    def __iter__(self):
        return iter(self.objects)

    def __contains__(self, obj_id: object) -> bool:
        return obj_id in self._index

    def split(self, name: str) -> tuple[ObjectSpec, ...]:
        """The objects a scene of split ``name`` draws from (:data:`SPLIT_OBJECTS`: ``"val"`` = the seen
        objects and the val stand-ins), or every object for ``"all"``; ValueError otherwise."""
        if name == "all":
            return self.objects
        if name not in SPLIT_OBJECTS:
            raise ValueError(f"unknown split {name!r}; valid splits: {', '.join(map(repr, SPLIT_OBJECTS))}, 'all'")
        return tuple(o for o in self.objects if o.split in SPLIT_OBJECTS[name])

    def get(self, obj_id: str) -> ObjectSpec:
        """The object with id ``obj_id``; KeyError naming close matches when there is none."""
        try:
            return self._index[obj_id]
        except KeyError:
            close = difflib.get_close_matches(str(obj_id), list(self._index), n=5, cutoff=0.5)
            hint = f"; did you mean {', '.join(close)}?" if close else ""
            raise KeyError(f"no object {obj_id!r} in the {self.object_set} catalogue{hint}") from None

    def ids(self, split: str = "all") -> tuple[str, ...]:
        """Object ids of a split (as :meth:`split`), in catalogue order."""
        return tuple(o.id for o in self.split(split))


# ---------------------------------------------------------------------------------------------
# loading
# ---------------------------------------------------------------------------------------------


def load_catalogue(object_set: str = "procedural") -> Catalogue:
    """Load an object catalogue.

    Args:
        object_set: ``"procedural"`` (the shipped catalogue.json, always available offline, plus the
            validation split's stand-ins of :mod:`graspenvs.objects.validation`) or
            ``"ycb"`` (ManiSkill's local YCB assets; nothing is downloaded), or ``"randomised"``
            (200 procedurally randomised training shapes, all in split ``"seen"``; never a benchmark
            split — :mod:`graspenvs.objects.randomised`).

    Raises:
        ValueError: unknown ``object_set``.
        FileNotFoundError: ``"ycb"`` requested but the YCB assets are not installed.
    """
    if object_set == "procedural":
        shipped = _load_procedural(CATALOGUE_FILE)
        extra = tuple(o for factory in _EXTRA_OBJECTS.values() for o in factory())
        return Catalogue(version=shipped.version, objects=shipped.objects + extra, object_set="procedural")
    if object_set == "ycb":
        return _load_ycb(ycb_asset_dir())
    if object_set in _GENERATED_SETS:
        return _GENERATED_SETS[object_set]()
    raise ValueError(f"unknown object set {object_set!r}; valid sets: {', '.join(map(repr, OBJECT_SETS))}")


_GENERATED_SETS: dict[str, Any] = {}  # object-set name -> () -> Catalogue, filled by register_object_set
_EXTRA_OBJECTS: dict[str, Any] = {}  # name -> () -> specs appended to the procedural catalogue


def register_procedural_objects(name: str, factory) -> None:
    """Append ``factory()`` (generated :class:`ObjectSpec`, e.g. the val split's stand-ins, which
    :mod:`graspenvs.objects.validation` registers on import) to ``load_catalogue("procedural")``."""
    _EXTRA_OBJECTS[name] = factory


def register_object_set(name: str, factory) -> None:
    """Make ``load_catalogue(name)`` return ``factory()`` (a generated catalogue, e.g. ``"randomised"``,
    which :mod:`graspenvs.objects.randomised` registers on import)."""
    if name not in OBJECT_SETS:
        raise ValueError(f"object set {name!r} is not one of {OBJECT_SETS}")
    _GENERATED_SETS[name] = factory


def load_catalogue_file(path: str | os.PathLike[str]) -> Catalogue:
    """Load a procedural catalogue from a JSON file with the same format as catalogue.json."""
    return _load_procedural(Path(path))


def _load_procedural(path: Path) -> Catalogue:
    with open(path, encoding="utf-8") as f:
        data = json.load(f)
    if "version" not in data or "objects" not in data:
        raise ValueError(f"{path}: a catalogue needs top-level 'version' and 'objects'")
    objects = tuple(ObjectSpec.from_dict(d) for d in data["objects"])
    return Catalogue(version=str(data["version"]), objects=objects, object_set="procedural")


# ---------------------------------------------------------------------------------------------
# YCB hook
# ---------------------------------------------------------------------------------------------


def ycb_asset_dir() -> Path:
    """Where ManiSkill keeps its YCB assets: ``mani_skill.ASSET_DIR / "assets" / "mani_skill2_ycb"``.

    ``GRASPENVS_YCB_DIR`` overrides it. ManiSkill's own location honours ``MS_ASSET_DIR``.
    """
    override = os.environ.get("GRASPENVS_YCB_DIR")
    if override:
        return Path(override)
    import mani_skill  # lazy: importing it costs seconds

    return Path(mani_skill.ASSET_DIR) / "assets" / "mani_skill2_ycb"


def _ycb_label(model_id: str) -> str:
    """``"013_apple"`` → ``"apple"``, ``"065-a_cups"`` → ``"cups"``, ``"003_cracker_box"`` → ``"cracker box"``."""
    return re.sub(r"^\d+(-[a-z])?_", "", model_id).replace("_", " ").strip()


YCB_ATTRIBUTES = ("split", "label", "category", "general", "colours", "shape", "functions")


def load_ycb_attributes(path: str | os.PathLike[str] = YCB_ATTRIBUTES_FILE) -> dict[str, dict[str, Any]]:
    """The YCB attribute table: model id → ``split``, ``label``, ``category``, ``general``, ``colours``,
    ``shape``, ``functions`` (the :class:`ObjectSpec` fields) and optionally ``rolls`` (never held for a
    place nor asked to carry one) and ``colours_checked``. ValueError names the file and the entry when
    one is malformed."""
    path = Path(path)
    try:
        models = json.loads(path.read_text(encoding="utf-8"))["models"]
        for model_id, attrs in models.items():
            missing = [k for k in YCB_ATTRIBUTES if k not in attrs]
            if missing or attrs["split"] not in SPLITS:
                raise ValueError(f"entry {model_id!r} lacks {missing} or has split {attrs.get('split')!r}")
    except (OSError, KeyError, TypeError, AttributeError, ValueError) as exc:
        raise ValueError(f"YCB attribute table {path} is unreadable or malformed ({exc}); it ships with graspenvs: "
                         "reinstall graspenvs, or restore the file with `git checkout`") from exc
    return models


def _ycb_fallback(model_id: str) -> dict[str, Any]:
    """Attributes of a model the table does not list: its name as label and category, seen split,
    no colours, shape or functions (only "give me the {label}" can name it)."""
    label = _ycb_label(model_id)
    return {"split": "seen", "label": label, "category": label, "general": "object", "colours": [],
            "shape": "object", "functions": []}


def _load_ycb(root: Path) -> Catalogue:
    info = root / "info_pick_v0.json"
    models = root / "models"
    if not info.is_file() or not models.is_dir() or not any(models.iterdir()):
        raise FileNotFoundError(
            f"YCB assets not found at {root} (expected {info.name} and models/). They are not "
            f"downloaded automatically; install them once with `{YCB_DOWNLOAD_HINT}` "
            "(set MS_ASSET_DIR to choose the location), or use object_set='procedural'.")
    with open(info, encoding="utf-8") as f:
        meta: dict[str, Any] = json.load(f)
    table = load_ycb_attributes()
    objects, untabled = [], []
    for model_id in sorted(meta):
        m = meta[model_id]
        if not (models / model_id).is_dir():
            continue
        scale = float(m.get("scales", [1.0])[0])
        bbox = m.get("bbox", {"min": [0, 0, 0], "max": [0.05, 0.05, 0.05]})
        size = tuple(float(x) for x in (np.asarray(bbox["max"]) - np.asarray(bbox["min"])) * scale)
        density = float(m.get("density", 1000.0))
        # estimate: half the bounding box filled (no mesh loading at catalogue time)
        mass = max(0.01, 0.5 * density * float(np.prod(size)))
        if model_id not in table:
            untabled.append(model_id)
        a = table.get(model_id) or _ycb_fallback(model_id)
        geometry: dict[str, Any] = {"kind": "ycb", "model_id": model_id, "scale": scale}
        if a.get("rolls"):
            geometry["rolls"] = True
        objects.append(ObjectSpec(
            id=model_id, split=a["split"], label=a["label"], category=a["category"], general=a["general"],
            colours=tuple(a["colours"]), shape=a["shape"], functions=tuple(a["functions"]), geometry=geometry,
            mass=round(mass, 4), friction=1.0, rgba=(0.7, 0.7, 0.7, 1.0), size=size,  # type: ignore[arg-type]
            object_set="ycb"))  # rgba unused: YCB meshes carry their own texture
    if not objects:
        raise FileNotFoundError(f"YCB info file {info} lists no model present under {models}; "
                                f"reinstall with `{YCB_DOWNLOAD_HINT}`")
    if untabled:
        warnings.warn(f"YCB models not in {YCB_ATTRIBUTES_FILE.name} load with their name as label and category, "
                      f"split 'seen' and no colours, shape or functions: {', '.join(untabled)}", stacklevel=3)
    return Catalogue(version="ycb", objects=tuple(objects), object_set="ycb")


# ---------------------------------------------------------------------------------------------
# mesh files
# ---------------------------------------------------------------------------------------------


def cache_dir() -> Path:
    """Root of the mesh cache: ``${GRASPENVS_CACHE:-~/.cache/graspenvs}``."""
    return Path(os.environ.get("GRASPENVS_CACHE") or Path.home() / ".cache" / "graspenvs")


def geometry_hash(geometry: dict[str, Any]) -> str:
    """Short content hash of a geometry dict (and the generator version)."""
    blob = json.dumps({"g": geometry, "v": GENERATOR_VERSION}, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()[:12]


def _atomic_write(path: Path, text: str) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _obj_text(mesh, name: str, normals: bool = False) -> str:
    body = mesh.export(file_type="obj", include_normals=normals, include_texture=False)
    return f"o {name}\n" + "\n".join(line for line in body.splitlines() if not line.startswith(("#", "o ")))\
        + "\n"


def mesh_folder(spec: ObjectSpec, version: str = "1") -> Path:
    """Cache folder of a procedural object's meshes (not necessarily existing yet)."""
    return cache_dir() / "meshes" / f"v{version}" / f"{spec.id}-{geometry_hash(spec.geometry)}"


def mesh_paths(spec: ObjectSpec, version: str | None = None) -> tuple[Path, list[Path]]:
    """Mesh files of an object: ``(visual, [collision part, ...])``.

    Procedural objects: the visual OBJ is the union of the convex parts; there is one OBJ per
    convex part (metres, origin at the bounding-box centre). Written once into the cache
    (see :func:`mesh_folder`), atomically, and re-used while ``done.json`` and every file exist.
    YCB objects: ManiSkill's own ``textured.obj`` and ``collision.ply`` (a multi-convex file;
    apply ``spec.geometry["scale"]``).

    Args:
        spec: the object.
        version: cache version folder; default: the shipped catalogue's version.

    Raises:
        FileNotFoundError: a YCB object whose files are missing.
    """
    if spec.geometry.get("kind") == "ycb":
        model_dir = ycb_asset_dir() / "models" / str(spec.geometry["model_id"])
        visual, collision = model_dir / "textured.obj", model_dir / "collision.ply"
        for p in (visual, collision):
            if not p.is_file():
                raise FileNotFoundError(f"YCB file {p} missing; reinstall with `{YCB_DOWNLOAD_HINT}`")
        return visual, [collision]
    folder = mesh_folder(spec, version or _shipped_version())
    stamp = folder / "done.json"
    if stamp.is_file():
        try:
            names = json.loads(stamp.read_text(encoding="utf-8"))["parts"]
            parts = [folder / n for n in names]
            if (folder / "visual.obj").is_file() and all(p.is_file() for p in parts):
                return folder / "visual.obj", parts
        except (ValueError, KeyError, TypeError):
            pass  # a broken stamp: regenerate below
    folder.mkdir(parents=True, exist_ok=True)
    meshes = shapes.build_parts(spec.geometry)
    names = [f"collision_{i:02d}.obj" for i in range(len(meshes))]
    for name, m in zip(names, meshes):
        _atomic_write(folder / name, _obj_text(m, name[:-4]))
    _atomic_write(folder / "visual.obj", _visual_text(meshes))
    _atomic_write(folder / "geometry.json", json.dumps(spec.geometry, sort_keys=True, indent=1) + "\n")
    _atomic_write(stamp, json.dumps({"id": spec.id, "hash": geometry_hash(spec.geometry), "parts": names}) + "\n")
    return folder / "visual.obj", [folder / n for n in names]


def _visual_text(meshes: Sequence[Any]) -> str:
    # unmerged vertices + per-vertex normals = flat shading (faceted parts render as they collide)
    visual = shapes.merged_mesh(meshes).copy()
    visual.unmerge_vertices()
    _ = visual.vertex_normals
    return _obj_text(visual, "visual", normals=True)


_VERSION: list[str] = []


def _shipped_version() -> str:
    if not _VERSION:
        with open(CATALOGUE_FILE, encoding="utf-8") as f:
            _VERSION.append(str(json.load(f)["version"]))
    return _VERSION[0]


# ---------------------------------------------------------------------------------------------
# printing
# ---------------------------------------------------------------------------------------------

_COLUMNS = ("id", "split", "label", "category", "general", "colours", "shape", "functions", "size cm", "mass g")


def _row(o: ObjectSpec) -> tuple[str, ...]:
    return (o.id, o.split, o.label, o.category, o.general, ", ".join(o.colours) or "-", o.shape,
            ", ".join(o.functions) or "-", "x".join(f"{s * 100:.1f}" for s in o.size), f"{o.mass * 1000:.0f}")


def catalogue_table(catalogue: Catalogue | Iterable[ObjectSpec], split: str | None = None) -> str:
    """A plain-text table of the catalogue (sizes in cm, masses in g) for printing from a CLI.

    Args:
        catalogue: a :class:`Catalogue` (or any iterable of specs).
        split: restrict to a split (as :meth:`Catalogue.split`; None: all objects).
    """
    if isinstance(catalogue, Catalogue):
        objs = catalogue.split(split or "all")
    else:
        objs = tuple(catalogue)
        if split is not None:
            if split not in SPLIT_OBJECTS:
                raise ValueError(f"unknown split {split!r}; valid splits: {', '.join(map(repr, SPLIT_OBJECTS))}")
            objs = tuple(o for o in objs if o.split in SPLIT_OBJECTS[split])
    rows = [_COLUMNS] + [_row(o) for o in objs]
    widths = [max(len(r[i]) for r in rows) for i in range(len(_COLUMNS))]
    fmt = "  ".join(f"{{:<{w}}}" for w in widths)
    lines = [fmt.format(*rows[0]).rstrip(), "  ".join("-" * w for w in widths)]
    lines += [fmt.format(*r).rstrip() for r in rows[1:]]
    lines.append(f"{len(objs)} objects")
    return "\n".join(lines)
