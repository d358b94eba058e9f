"""User-supplied proposers and policies: ``package.module:factory`` import paths and entry points.

A plug-in name is either

* an import path ``"package.module:attribute"`` (the module must be importable where the episode runs:
  installed, or on ``PYTHONPATH`` — worker processes inherit both), or
* the name of an entry point in the group :data:`PROPOSER_GROUP` / :data:`POLICY_GROUP` of an
  installed distribution, e.g. in the user's ``pyproject.toml``::

      [project.entry-points."graspenvs.proposers"]
      my_grasps = "my_pkg.grasps:make_proposer"

The attribute must be callable (a class or a factory function); the registries
(:func:`grasp_models.registry.make_proposer`, :func:`policies.registry.make_policy`) call it and check
what it returns.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Collection
from importlib.metadata import entry_points
from typing import Any

PROPOSER_GROUP = "graspenvs.proposers"
POLICY_GROUP = "graspenvs.policies"


def is_import_path(name: str) -> bool:
    """True for ``"module:attribute"`` names."""
    return ":" in name


def plugin_names(group: str) -> tuple[str, ...]:
    """Names of the installed entry points in ``group``, sorted."""
    return tuple(sorted({ep.name for ep in entry_points(group=group)}))


def load_plugin(name: str, group: str, kind: str) -> Callable[..., Any]:
    """The callable that ``name`` (an import path or an entry-point name in ``group``) refers to.

    ``kind`` ("proposer", "policy") only words the errors. Raises ``ValueError`` saying what is wrong
    (a module that does not import, a missing attribute, no such entry point) or ``TypeError`` (an
    object that is not callable).
    """
    if is_import_path(name):
        module_name, _, attr = name.partition(":")
        if not module_name or not attr:
            raise ValueError(f"{kind} {name!r}: an import path is 'package.module:attribute'")
        try:
            obj: Any = importlib.import_module(module_name)
        except ImportError as e:
            raise ValueError(f"{kind} {name!r}: cannot import module {module_name!r} ({e}); install it or put "
                             "its folder on PYTHONPATH") from e
        for part in attr.split("."):
            if not hasattr(obj, part):
                raise ValueError(f"{kind} {name!r}: module {module_name!r} has no attribute {attr!r}")
            obj = getattr(obj, part)
    else:
        found = [ep for ep in entry_points(group=group) if ep.name == name]
        if not found:
            raise ValueError(f"{kind} {name!r}: no entry point of that name in group {group!r}")
        try:
            obj = found[0].load()
        except Exception as e:  # a broken plug-in must say which entry point broke
            raise ValueError(f"{kind} {name!r}: loading entry point {found[0].value!r} failed: {e}") from e
    if not callable(obj):
        raise TypeError(f"{kind} {name!r}: {type(obj).__name__} object is not callable (give a class or a factory)")
    return obj


def names_with_plugins(builtin: tuple[str, ...], group: str) -> tuple[str, ...]:
    """``builtin`` names followed by the installed entry points of ``group`` that do not shadow one."""
    return builtin + tuple(n for n in plugin_names(group) if n not in builtin)


def resolve(name: str, builtin: Collection[str], group: str, kind: str) -> Callable[..., Any] | None:
    """None when ``name`` is built in, else the plug-in's callable (:func:`load_plugin`); ValueError
    listing the choices when it is neither."""
    if name in builtin:
        return None
    if is_import_path(name) or name in plugin_names(group):
        return load_plugin(name, group, kind)
    raise ValueError(f"unknown {kind} {name!r}; choose one of {list(names_with_plugins(tuple(builtin), group))} "
                     "or give a plug-in as 'package.module:factory'")
