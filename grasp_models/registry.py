"""Proposers by name, for the CLI and the rollout workers."""

from __future__ import annotations

from typing import Any


def _antipodal(**kwargs: Any):
    from grasp_models.antipodal import AntipodalProposer

    return AntipodalProposer(**kwargs)


def _diffusion(**kwargs: Any):
    from grasp_models.diffusion.proposer import DiffusionProposer

    return DiffusionProposer(**kwargs)


PROPOSERS = {"antipodal": _antipodal, "diffusion": _diffusion}


def make_place_proposer(**kwargs: Any):
    """The place-candidate proposer (privileged, A²-style); ``kwargs`` go to its constructor."""
    from grasp_models.place_proposer import PlaceProposer

    return PlaceProposer(**kwargs)


def make_proposer(name: str, **kwargs: Any):
    """Build a grasp proposer by name (``antipodal``, ``diffusion``); ``kwargs`` go to its constructor.

    ``diffusion`` loads the shipped checkpoint ``grasp_models/checkpoints/diffusion_v1.pt`` unless
    ``checkpoint=`` names another file.
    """
    if name not in PROPOSERS:
        raise ValueError(f"unknown proposer {name!r}; choose one of {sorted(PROPOSERS)}")
    return PROPOSERS[name](**kwargs)
