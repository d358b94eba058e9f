"""Grasp proposers by name, for the CLI, the rollout workers, the data generators and the benches.

Each built-in name is a preset of :mod:`grasp_models.presets` (``graspenvs-eval proposers`` lists them
with a line each, ``graspenvs-eval proposers --show NAME`` prints every knob). Any other proposer
plugs in by import path (``"my_pkg.module:factory"``) or by an entry point of the group
``graspenvs.proposers`` (:mod:`graspenvs.plugins`); it must satisfy
:class:`graspenvs.proposals.GraspProposer`.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

from grasp_models.presets import PRESETS, Preset, apply_overrides
from graspenvs.plugins import PROPOSER_GROUP, names_with_plugins, resolve
from graspenvs.proposals import GraspProposer

# The proposer of the CLI, the Table-4 matrix and the default job (the shipped proposers compared:
# docs/results.md, "Grasp proposers compared").
DEFAULT_PROPOSER = "diffusion"
PROPOSER_NAMES = tuple(PRESETS)


def make_place_proposer(**kwargs: Any):
    """The place-candidate proposer (privileged, A²-style); ``kwargs`` go to its constructor."""
    from grasp_models.place_proposer import PlaceProposer

    return PlaceProposer(**kwargs)


def proposer_names() -> tuple[str, ...]:
    """The built-in names and the installed ``graspenvs.proposers`` entry points."""
    return names_with_plugins(PROPOSER_NAMES, PROPOSER_GROUP)


def resolve_proposer(name: str) -> Callable[..., Any] | None:
    """The plug-in factory behind ``name`` (import path or entry point), None for a built-in name;
    ValueError if it is neither."""
    return resolve(name, PRESETS, PROPOSER_GROUP, "proposer")


def proposer_preset(name: str, overrides: Mapping[str, Any] | None = None) -> Preset:
    """The preset of the built-in ``name`` with ``overrides`` applied (:func:`~grasp_models.presets.apply_overrides`);
    ValueError for a plug-in or an unknown name, or a bad override."""
    if name not in PRESETS:
        resolve_proposer(name)  # an unknown name raises, listing the choices
        raise ValueError(f"proposer {name!r} is a plug-in: its knobs are its factory's keyword arguments, "
                         "not a preset (no --set / proposers --show)")
    return apply_overrides(PRESETS[name], overrides or {})


def make_proposer(name: str, overrides: Mapping[str, Any] | None = None, **kwargs: Any):
    """Build a grasp proposer by name.

    For a built-in name, ``overrides`` and ``kwargs`` are knob overrides of its preset (dotted keys or
    nested dicts, e.g. ``make_proposer("diffusion", num_grasps=16, refiner={"generations": 5})`` or
    ``make_proposer("diffusion", {"refiner.pitch_tolerance": 0.05})``; ``refiner=None`` /
    ``evaluator=None`` turn a stage off). A plug-in (import path or entry point) is called with
    ``kwargs`` and must return an object with ``propose``
    (:class:`~graspenvs.proposals.GraspProposer`), else ``TypeError``.
    """
    factory = resolve_proposer(name)
    if factory is None:
        proposer = proposer_preset(name, {**(overrides or {}), **kwargs}).build()
    else:
        if overrides:
            raise ValueError(f"proposer {name!r} is a plug-in: give its factory's keyword arguments, not overrides")
        proposer = factory(**kwargs)
    if not isinstance(proposer, GraspProposer):
        raise TypeError(f"proposer {name!r} built a {type(proposer).__name__}, which has no propose(points, "
                        "segmentation=, rng=, colors=) method")
    return proposer
