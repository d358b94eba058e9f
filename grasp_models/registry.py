"""Proposers by name, for the CLI and the rollout workers."""

from __future__ import annotations

from typing import Any


def _antipodal(**kwargs: Any):
    from grasp_models.antipodal import AntipodalProposer

    return AntipodalProposer(**kwargs)


PROPOSERS = {"antipodal": _antipodal}


def make_place_proposer(**kwargs: Any):
    """The place-candidate proposer (privileged, A²-style); ``kwargs`` go to its constructor."""
    from grasp_models.place_proposer import PlaceProposer

    return PlaceProposer(**kwargs)


def make_proposer(name: str, **kwargs: Any):
    """Build a grasp proposer by name (``antipodal``); ``kwargs`` go to its constructor."""
    if name not in PROPOSERS:
        raise ValueError(f"unknown proposer {name!r}; choose one of {sorted(PROPOSERS)}")
    return PROPOSERS[name](**kwargs)
