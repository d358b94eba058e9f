"""Random valid and malformed inputs for robustness checks (``tests/test_fuzz.py``, ``bench/fuzz.py``).

The env's documented answers to bad input (``SCENE_ERRORS``, ``ACTION_ERRORS``) are the only
exceptions a fuzzed input may raise; anything else — another exception, a crash, a hang — is a bug,
and so is a malformed input that is silently accepted. All draws come from the given generator.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from typing import Any

import numpy as np

# options={"scene": ...}: KeyError = unknown object id, TypeError = not a ClutterScene / dict.
SCENE_ERRORS = (ValueError, KeyError, TypeError)
ACTION_ERRORS = (ValueError,)


def _drop_required_key(d: dict, rng: np.random.Generator) -> None:
    del d[str(rng.choice(["object_ids", "poses", "instruction", "target_indices"]))]


def _unknown_key(d: dict, rng: np.random.Generator) -> None:
    d["colour_of_the_day"] = "teal"


def _nan_pose(d: dict, rng: np.random.Generator) -> None:
    d["poses"][int(rng.integers(len(d["poses"])))][int(rng.integers(7))] = float(rng.choice([np.nan, np.inf, -np.inf]))


def _zero_quaternion(d: dict, rng: np.random.Generator) -> None:
    d["poses"][int(rng.integers(len(d["poses"])))][3:7] = [0.0, 0.0, 0.0, 0.0]


def _scaled_quaternion(d: dict, rng: np.random.Generator) -> None:
    i = int(rng.integers(len(d["poses"])))
    d["poses"][i][3:7] = [float(x) * 3.0 for x in d["poses"][i][3:7]]


def _target_out_of_range(d: dict, rng: np.random.Generator) -> None:
    d["target_indices"] = [len(d["object_ids"]) + int(rng.integers(0, 5)) if rng.random() < 0.7 else -1]


def _no_target(d: dict, rng: np.random.Generator) -> None:
    d["target_indices"] = []


def _unknown_object(d: dict, rng: np.random.Generator) -> None:
    d["object_ids"][int(rng.integers(len(d["object_ids"])))] = "unicorn_plush"


def _pose_shape(d: dict, rng: np.random.Generator) -> None:
    d["poses"] = d["poses"][:-1] if rng.random() < 0.5 else [p[:6] for p in d["poses"]]


def _wrong_types(d: dict, rng: np.random.Generator) -> None:
    key = str(rng.choice(["poses", "object_ids", "target_indices", "instruction"]))
    d[key] = {"poses": "abc", "object_ids": "block_blue", "target_indices": ["zero"], "instruction": 42}[key]


def _other_object_set(d: dict, rng: np.random.Generator) -> None:
    d["object_set"] = "ycb" if d.get("object_set") != "ycb" else "procedural"


SCENE_MUTATIONS: dict[str, Callable[[dict, np.random.Generator], None]] = {
    f.__name__.lstrip("_"): f for f in (_drop_required_key, _unknown_key, _nan_pose, _zero_quaternion,
                                        _scaled_quaternion, _target_out_of_range, _no_target, _unknown_object,
                                        _pose_shape, _wrong_types, _other_object_set)
}


def malformed_scene(valid: dict[str, Any], rng: np.random.Generator) -> tuple[str, dict[str, Any]]:
    """(mutation name, a copy of the scene dict ``valid`` with one random defect)."""
    name = str(rng.choice(sorted(SCENE_MUTATIONS)))
    d = copy.deepcopy(valid)
    SCENE_MUTATIONS[name](d, rng)
    return name, d


def malformed_action(rng: np.random.Generator) -> tuple[str, Any]:
    """(defect name, an action the env must refuse with ValueError)."""
    base = [0.0, 0.0, 0.03, 0.0, 1.0, 0.0, 0.0, 0.05]
    kind = str(rng.choice(["nan", "inf", "zero_quat", "short", "long", "far", "below_table", "wide", "negative_width",
                           "string", "none", "nested"]))
    a: Any = list(base)
    if kind == "nan":
        a[int(rng.integers(8))] = np.nan
    elif kind == "inf":
        a[int(rng.integers(8))] = float(rng.choice([np.inf, -np.inf]))
    elif kind == "zero_quat":
        a[3:7] = [0.0] * 4
    elif kind == "short":
        a = a[: int(rng.integers(0, 7))]
    elif kind == "long":
        a = a + [0.0] * int(rng.integers(1, 5))
    elif kind == "far":
        a[int(rng.integers(2))] = float(rng.choice([-1.0, 1.0])) * float(rng.uniform(0.6, 1e6))
    elif kind == "below_table":
        a[2] = -float(rng.uniform(0.01, 10.0))
    elif kind == "wide":
        a[7] = float(rng.uniform(0.09, 5.0))
    elif kind == "negative_width":
        a[7] = -float(rng.uniform(1e-3, 1.0))
    elif kind == "string":
        a = "grasp the mug"
    elif kind == "none":
        a = None
    elif kind == "nested":
        a = [a, a]
    return kind, a
