"""One frozen, typed preset per registered grasp-proposer name: every stage and knob with its shipped value.

``graspenvs-eval proposers`` lists the names, ``graspenvs-eval proposers --show NAME`` prints a preset
knob by knob, and ``graspenvs-eval --proposer NAME --set KEY=VALUE`` (or
``make_proposer(NAME, KEY=VALUE)``) overrides knobs (:func:`apply_overrides`). A preset is a tree:

* :class:`Preset` — the name, a one-line summary, ``num_grasps`` (K, the most proposals returned),
  ``seed`` (of the rng a ``propose`` without one uses) and ``threads`` (torch intra-op threads while
  proposing; None leaves torch's setting), then its ``stage``;
* the stage: :class:`AntipodalStage`, :class:`DiffusionStage`, :class:`LieGraspStage` (one proposer
  each) or :class:`EvaluatedStage` (a base stage → :class:`~grasp_models.constraints.GraspConstraints`
  → the learned evaluator → :class:`~grasp_models.genetic_refiner.GeneticRefiner` → ranking).

Each stage dataclass holds exactly the knobs of the class it builds (documented in that class's
``Args``); a knob lives at one level: K, the seed and the threads are the preset's and a composition
passes them to its base (the base is asked for ``max(candidates, K)`` grasps). Override keys are the
stage's knobs, dotted into sub-stages (``refiner.level_tolerance``, ``base.num_anchors``,
``constraints.voxel_size``), or ``num_grasps`` / ``seed`` / ``threads``.

The classes' own defaults equal these values except for the knobs marked :func:`bare` below (with
what the class does instead); ``tests/test_presets.py`` checks that. Checkpoint entries name a shipped
file in ``grasp_models/checkpoints/`` by its file name, or give a path
(:func:`~grasp_models.checkpoint_file.checkpoint_path`).
"""

from __future__ import annotations

import dataclasses
import json
import os
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any, ClassVar, Union

from grasp_models.checkpoint_file import checkpoint_path
from grasp_models.constraints import GraspConstraints
from grasp_models.genetic_refiner import GeneticRefiner
from grasp_models.pointcloud import TABLE_BAND
from graspenvs.table import TABLE_Z


def bare(why: str) -> dict[str, str]:
    """Field metadata of a knob whose class default is bare, unlike the preset's value; ``why`` says what
    the class does by default (``tests/test_presets.py`` checks every other class default against the preset)."""
    return {"bare": why}


@dataclass(frozen=True)
class AntipodalStage:
    """Knobs of :class:`~grasp_models.antipodal.AntipodalProposer` (its ``Args``)."""

    num_samples: int
    friction_coef: float
    max_width: float
    table_z: float
    min_height_above_table: float
    voxel_size: float
    num_approaches: int
    max_approach_z: float
    depth_offsets: tuple[float, ...]
    width_margin: float
    min_width_margin: float
    min_contact_distance: float
    table_clearance: float
    min_points_in_grasp: int
    normal_k: int
    max_contact_curvature: float
    background_ids: tuple[int, ...]
    nms_distance: float
    nms_angle_deg: float
    include_wrist: bool
    collision_padding: float | None
    footprint_grasps: bool
    footprint_depth: float

    BUILDS: ClassVar[str] = "grasp_models.antipodal.AntipodalProposer"

    def build(self, num_grasps: int, seed: int, threads: int | None):
        from grasp_models.antipodal import AntipodalProposer

        return AntipodalProposer(num_grasps=num_grasps, seed=seed, **_knobs(self))


@dataclass(frozen=True)
class DiffusionStage:
    """Knobs of :class:`~grasp_models.diffusion.proposer.DiffusionProposer` (its ``Args``)."""

    checkpoint: str = field(metadata=bare("None: the shipped diffusion_v2.pt"))
    num_anchors: int
    samples_per_anchor: int = field(metadata=bare("None: the checkpoint config's inference value"))
    ddim_steps_global: int = field(metadata=bare("None: the checkpoint config's inference value"))
    ddim_steps_local: int = field(metadata=bare("None: the checkpoint config's inference value"))
    voxel_size: float
    collision_padding: float
    min_points_in_grasp: int
    table_clearance: float
    padded_table_test: bool
    nms_distance: float
    nms_angle_deg: float
    retreats: tuple[float, ...]
    refine_width: bool
    width_margin: float
    open_fallback: str
    rescore: bool
    anchors_per_focus_object: int
    balance_objects: bool = field(metadata=bare("None: True for an unconditioned checkpoint, False for a conditioned one"))
    guidance: float

    BUILDS: ClassVar[str] = "grasp_models.diffusion.proposer.DiffusionProposer"

    def build(self, num_grasps: int, seed: int, threads: int | None):
        from grasp_models.diffusion.proposer import DiffusionProposer

        return DiffusionProposer(**{**_knobs(self), "checkpoint": checkpoint_path(self.checkpoint)},
                                 num_grasps=num_grasps, seed=seed, threads=threads)


@dataclass(frozen=True)
class LieGraspStage:
    """Knobs of :class:`~grasp_models.liegrasp.proposer.LieGraspProposer` (its ``Args``)."""

    checkpoint: str = field(metadata=bare("None: the shipped liegrasp_v1.pt"))
    approach_offsets: tuple[float, ...]
    refine_top: int
    constraints: GraspConstraints = field(metadata=bare("None: GraspConstraints()"))
    min_width: float
    nms_distance: float
    nms_angle_deg: float
    balance_objects: bool

    BUILDS: ClassVar[str] = "grasp_models.liegrasp.proposer.LieGraspProposer"

    def build(self, num_grasps: int, seed: int, threads: int | None):
        from grasp_models.liegrasp.proposer import LieGraspProposer

        return LieGraspProposer(**{**_knobs(self), "checkpoint": checkpoint_path(self.checkpoint)},
                                num_grasps=num_grasps, seed=seed, threads=threads)


BaseStage = AntipodalStage | DiffusionStage | LieGraspStage


@dataclass(frozen=True)
class EvaluatedStage:
    """Knobs of :class:`~grasp_models.evaluated_proposer.EvaluatedProposer` (its ``Args``) and what it wraps:
    ``base`` (the base proposer's stage), ``candidates`` (grasps asked of the base: ``max(candidates, K)``),
    ``evaluator`` (checkpoint, or None: the base's own ranking), ``refiner`` (None: no refinement)."""

    base: BaseStage
    candidates: int
    evaluator: str | None = field(metadata=bare("required by the class (a model, a checkpoint path or None)"))
    constraints: GraspConstraints = field(metadata=bare("None: GraspConstraints()"))
    refiner: GeneticRefiner | None = field(metadata=bare("None: no refinement (the '+ evaluator' ablation)"))
    resample_below: float | None = field(metadata=bare("None: no resampling"))
    min_object_points: int
    min_score: float | None = field(metadata=bare("None: no score floor"))
    min_keep: int
    nms_distance: float
    nms_angle_deg: float
    balance_objects: bool = field(metadata=bare("None: True, False for a language-conditioned base"))

    BUILDS: ClassVar[str] = "grasp_models.evaluated_proposer.EvaluatedProposer"

    def __post_init__(self) -> None:
        if self.refiner is not None and self.evaluator is None:
            raise ValueError("genetic refinement maximises the evaluator score: give an evaluator, or set the "
                             "refiner to None")
        if self.candidates < 1:
            raise ValueError(f"candidates must be ≥ 1, got {self.candidates}")

    def build(self, num_grasps: int, seed: int, threads: int | None):
        from grasp_models.evaluated_proposer import EvaluatedProposer

        base = self.base.build(max(int(self.candidates), int(num_grasps)), seed, threads)
        knobs = {k: v for k, v in _knobs(self).items() if k not in ("base", "candidates", "evaluator")}
        evaluator = None if self.evaluator is None else checkpoint_path(self.evaluator)
        return EvaluatedProposer(base, evaluator, num_grasps=num_grasps, seed=seed, threads=threads, **knobs)


Stage = AntipodalStage | DiffusionStage | LieGraspStage | EvaluatedStage


@dataclass(frozen=True)
class Preset:
    """A registered proposer: ``name``, a one-line ``summary``, K / seed / threads, and its ``stage``."""

    name: str
    summary: str
    num_grasps: int
    seed: int
    threads: int | None
    stage: Stage

    def build(self):
        """The proposer this preset describes (loads its checkpoints)."""
        if self.num_grasps < 1:
            raise ValueError(f"num_grasps must be ≥ 1, got {self.num_grasps}")
        return self.stage.build(self.num_grasps, self.seed, self.threads)


def _knobs(stage) -> dict[str, Any]:
    """A stage's knobs as constructor keywords (sub-stages stay dataclass instances)."""
    return {f.name: getattr(stage, f.name) for f in dataclasses.fields(stage)}


# ------------------------------------------------------------------------------------------ the presets
ANTIPODAL_SAMPLER = AntipodalStage(
    num_samples=256, friction_coef=0.5, max_width=0.08, table_z=TABLE_Z, min_height_above_table=TABLE_BAND,
    voxel_size=0.004, num_approaches=12, max_approach_z=0.3, depth_offsets=(0.0, -0.006), width_margin=0.01,
    min_width_margin=0.004, min_contact_distance=0.004, table_clearance=0.002, min_points_in_grasp=4,
    normal_k=16, max_contact_curvature=0.07, background_ids=(-1,), nms_distance=0.01, nms_angle_deg=20.0,
    include_wrist=True, collision_padding=None, footprint_grasps=True, footprint_depth=0.015)

DIFFUSION_SAMPLER = DiffusionStage(
    checkpoint="diffusion_v2.pt", num_anchors=256, samples_per_anchor=3, ddim_steps_global=5,
    ddim_steps_local=5, voxel_size=0.004, collision_padding=0.003, min_points_in_grasp=10,
    table_clearance=0.002, padded_table_test=True, nms_distance=0.01, nms_angle_deg=20.0,
    retreats=(0.0, 0.01, 0.02), refine_width=True, width_margin=0.01, open_fallback="always", rescore=True,
    anchors_per_focus_object=32, balance_objects=True, guidance=0.5)
LANG_DIFFUSION_SAMPLER = replace(DIFFUSION_SAMPLER, checkpoint="diffusion_lang_v1.pt", balance_objects=False)

CONSTRAINTS = GraspConstraints(min_width=0.01, max_approach_z=0.3, min_points_in_grasp=10, collision_padding=0.003,
                               table_clearance=0.002, voxel_size=0.004)

LIEGRASP_REGRESSOR = LieGraspStage(
    checkpoint="liegrasp_v1.pt", approach_offsets=(0.02, 0.01, 0.0, -0.01, -0.02), refine_top=128,
    constraints=CONSTRAINTS, min_width=0.02, nms_distance=0.01, nms_angle_deg=20.0, balance_objects=True)

PLAIN_REFINER = GeneticRefiner(
    population=64, generations=3, crossover_rate=0.5, mutation_pos_sigma=0.003, mutation_rot_sigma_deg=5.0,
    mutation_width_sigma=0.003, mutation_depth_sigma=0.006, max_shift=0.015, max_turn_deg=20.0,
    mate_distance=0.03, min_gain=0.02, depth_steps=(0.004, 0.008, 0.012), yaw_steps_deg=(), pitch_steps_deg=(),
    level_steps_deg=(), level_tolerance=0.0, pitch_tolerance=0.0)
# The diffusion composition turns each grasp about its approach, then towards a vertical approach,
# before the depth search. The level search (level_steps_deg, level_tolerance) stays available through
# --set; it is off because it showed no benefit on the val split (docs/results.md, "Defaults
# re-decided on the validation split").
DIFFUSION_REFINER = replace(PLAIN_REFINER, yaw_steps_deg=(-45.0, -22.5, 22.5, 45.0),
                            pitch_steps_deg=(10.0, 20.0, 30.0))

# The composition as the analytic and LieGrasPFormer bases ship it (their bases cannot be aimed at
# objects, so no resampling); the diffusion bases add resampling and their own refiner.
EVALUATED = EvaluatedStage(
    base=ANTIPODAL_SAMPLER, candidates=128, evaluator="evaluator_v2.pt", constraints=CONSTRAINTS,
    refiner=PLAIN_REFINER, resample_below=None, min_object_points=30, min_score=0.3, min_keep=8,
    nms_distance=0.01, nms_angle_deg=20.0, balance_objects=True)


def _preset(name: str, summary: str, stage: Stage, threads: int | None = 1) -> Preset:
    return Preset(name=name, summary=summary, num_grasps=64, seed=0, threads=threads, stage=stage)


PRESETS: dict[str, Preset] = {p.name: p for p in (
    _preset("diffusion", "diffusion samples → constraint filter → evaluator (v4) → resampling of weak objects → "
            "genetic refinement (yaw, pitch, depth searches) → score floor → object-balanced NMS",
            replace(EVALUATED, base=DIFFUSION_SAMPLER, evaluator="evaluator_v4.pt", refiner=DIFFUSION_REFINER,
                    resample_below=0.7)),
    _preset("diffusion-raw", "the diffusion model alone (diffusion_v2), ranked by its own quality head",
            DIFFUSION_SAMPLER),
    _preset("diffusion-lang", "the language-conditioned diffusion model (negative-prompt guidance), ranked by "
            "predicted quality × P(on an instructed object); needs the instruction", LANG_DIFFUSION_SAMPLER),
    _preset("diffusion-lang+eval", "diffusion-lang's samples through the diffusion composition (evaluator v2), ranked "
            "by evaluator score × the object's target probability",
            replace(EVALUATED, base=LANG_DIFFUSION_SAMPLER, resample_below=0.7, balance_objects=False)),
    _preset("antipodal", "the analytic antipodal sampler (no learned model)", ANTIPODAL_SAMPLER, threads=None),
    _preset("antipodal+eval", "the antipodal sampler's grasps → constraint filter → evaluator (v2) → genetic "
            "refinement → score floor → object-balanced NMS", EVALUATED),
    _preset("liegrasp", "LieGrasPFormer: one forward pass regresses an se(3) grasp per point, approach refinement, NMS",
            LIEGRASP_REGRESSOR),
    _preset("liegrasp-pointnet", "LieGrasPFormer without the offset-attention blocks (the PointNet++ ablation)",
            replace(LIEGRASP_REGRESSOR, checkpoint="liegrasp_pointnet_v1.pt")),
    _preset("liegrasp+eval", "LieGrasPFormer's grasps through the evaluator composition (evaluator v2)",
            replace(EVALUATED, base=LIEGRASP_REGRESSOR)),
)}


# ------------------------------------------------------------------------------------------ overrides
PRESET_KNOBS = ("num_grasps", "seed", "threads")  # the keys resolved on the Preset, not on its stage


def apply_overrides(preset: Preset, overrides: Mapping[str, Any]) -> Preset:
    """``preset`` with knobs replaced: keys as in the module docstring (dotted, or a nested dict per
    sub-stage: ``{"refiner": {"generations": 5}}`` ≡ ``{"refiner.generations": 5}``); a sub-stage set to
    None is off (``refiner``, ``evaluator``); a dict for a sub-stage that is off builds it from the
    class defaults plus those knobs. Values are checked against the knob's type (lists become tuples,
    ints floats where a float is wanted). ValueError names an unknown key or a wrong value."""
    out = preset
    for key, value in overrides.items():
        path = key.split(".")
        try:
            if path[0] in PRESET_KNOBS:
                out = _set(out, path, value, "")
            else:
                out = replace(out, stage=_set(out.stage, path, value, ""))
        except ValueError as exc:
            raise ValueError(f"proposer {preset.name!r}: {exc}") from None
    return out


def _knob_names(obj) -> list[str]:
    return list(PRESET_KNOBS) if isinstance(obj, Preset) else [f.name for f in dataclasses.fields(obj)]


def _set(obj, path: list[str], value: Any, prefix: str):
    """``obj`` (a stage) with the knob at ``path`` set to ``value``; ``prefix`` is the dotted path of ``obj``."""
    name, key = path[0], prefix + path[0]
    if name not in _knob_names(obj):
        known = _knob_names(obj) + ([] if prefix or isinstance(obj, Preset) else list(PRESET_KNOBS))
        raise ValueError(f"unknown knob {key!r}; the knobs{' of ' + prefix.rstrip('.') if prefix else ''} are "
                         f"{', '.join(known)}")
    current = getattr(obj, name)
    if len(path) > 1:
        if not dataclasses.is_dataclass(current):
            raise ValueError(f"{key} is {'off (None)' if current is None else 'a value, not a stage'}; set it as "
                             f"a whole, e.g. {name}={{\"{path[1]}\": ...}}")
        new = _set(current, path[1:], value, key + ".")
    else:
        new = _coerce(value, typing.get_type_hints(type(obj))[name], current, key)
    try:
        return replace(obj, **{name: new})
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{key}: {exc}") from None


def _coerce(value: Any, hint: Any, current: Any, key: str) -> Any:
    """``value`` as a knob of type ``hint`` (a dict is merged into ``current`` when that is a stage);
    ValueError when it is not one."""
    arms = typing.get_args(hint) if typing.get_origin(hint) in (Union, types.UnionType) else (hint,)
    if value is None:
        if type(None) in arms:
            return None
        raise ValueError(f"{key} cannot be None")
    for arm in arms:
        if dataclasses.is_dataclass(arm):
            if isinstance(value, arm):
                return value
            if isinstance(value, Mapping) and isinstance(current, arm):
                for k, v in value.items():
                    current = _set(current, k.split("."), v, key + ".")
                return current
            if isinstance(value, Mapping) and current is None:
                try:
                    return arm(**value)
                except (TypeError, ValueError) as exc:
                    raise ValueError(f"{key}: {exc}") from None
        elif typing.get_origin(arm) is tuple and isinstance(value, (list, tuple)):
            item = typing.get_args(arm)[0]
            return tuple(_coerce(v, item, None, f"{key}[{i}]") for i, v in enumerate(value))
        elif arm is bool and isinstance(value, bool):
            return value
        elif isinstance(value, bool):
            continue
        elif arm is float and isinstance(value, (int, float)):
            return float(value)
        elif arm is int and isinstance(value, int):
            return value
        elif arm is str and isinstance(value, (str, os.PathLike)):
            return str(value)
    raise ValueError(f"{key} must be {_type_name(hint)}, got {value!r}")


def _type_name(hint: Any) -> str:
    return getattr(hint, "__name__", None) or str(hint).replace("typing.", "").replace("NoneType", "None")


def parse_assignments(items: list[str]) -> dict[str, Any]:
    """``["KEY=VALUE", ...]`` (VALUE as JSON; a bare word is a string) → ``{KEY: value}``, for ``--set``."""
    out: dict[str, Any] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        if not sep or not key:
            raise ValueError(f"set: expected KEY=VALUE (VALUE as JSON, e.g. refiner.pitch_tolerance=0.05), got {item!r}")
        try:
            out[key] = json.loads(raw)
        except json.JSONDecodeError:
            out[key] = raw
    return out


def parse_variant(spec: str) -> tuple[str, str, dict[str, Any]]:
    """A bench's ``--variant`` ``NAME=KIND:{json overrides}`` → (NAME, KIND, overrides for
    :func:`apply_overrides`); ValueError when it is not of that form."""
    name, sep, rest = spec.partition("=")
    kind, sep2, raw = rest.partition(":")
    if not (sep and sep2 and name and kind):
        raise ValueError(f"--variant: expected NAME=KIND:JSON, e.g. 'ga5=diffusion:{{\"refiner\": "
                         f"{{\"generations\": 5}}}}', got {spec!r}")
    try:
        overrides = json.loads(raw)
    except json.JSONDecodeError as exc:
        raise ValueError(f"--variant {name}: the overrides are not JSON ({exc})") from None
    if not isinstance(overrides, dict):
        raise TypeError(f"--variant {name}: the overrides must be a JSON object, got {raw!r}")
    return name, kind, overrides


def proposer_table(names: list[str], variants: list[str]) -> dict[str, tuple[str, dict[str, Any]]]:
    """A bench's proposers: ``--proposers`` registry names as themselves, then each ``--variant``
    (:func:`parse_variant`), as display name → (registry name, overrides)."""
    table: dict[str, tuple[str, dict[str, Any]]] = {name: (name, {}) for name in names}
    for spec in variants:
        name, kind, overrides = parse_variant(spec)
        table[name] = (kind, overrides)
    return table


def preset_lines(preset: Preset) -> list[str]:
    """Every knob of ``preset`` as ``key = value`` (JSON values, ready for ``--set``), stage by stage."""
    lines = [f"{preset.name}: {preset.summary}"]
    lines += [f"  {k} = {json.dumps(getattr(preset, k))}" for k in PRESET_KNOBS]

    def walk(stage, prefix: str) -> None:
        built = getattr(stage, "BUILDS", f"{type(stage).__module__}.{type(stage).__name__}")
        lines.append(f"  # {prefix.rstrip('.') or 'stage'}: {built}")
        subs = []
        for f in dataclasses.fields(stage):
            v = getattr(stage, f.name)
            if dataclasses.is_dataclass(v):
                subs.append((f.name, v))
            else:
                lines.append(f"  {prefix}{f.name} = {json.dumps(v)}")
        for name, v in subs:
            walk(v, f"{prefix}{name}.")

    walk(preset.stage, "")
    return lines


__all__ = ["ANTIPODAL_SAMPLER", "CONSTRAINTS", "DIFFUSION_REFINER", "DIFFUSION_SAMPLER", "EVALUATED",
           "LANG_DIFFUSION_SAMPLER", "LIEGRASP_REGRESSOR", "PLAIN_REFINER", "PRESETS", "AntipodalStage",
           "DiffusionStage", "EvaluatedStage", "LieGraspStage", "Preset", "apply_overrides", "parse_assignments",
           "parse_variant", "preset_lines"]
