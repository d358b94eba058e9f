"""Collect seen-object shape descriptors and fit the shape classifier (the shipped ``shape_classifier_v2.json``).

Each object of ``--scenes`` seen pick scenes is described from the points the grounding would use
(:func:`collect`); the classifier is fitted on the first 75 % and scored on the rest, then refitted on
all of them and written with its data's summary.

Run: ``python -m grasp_models.language.fit_shape_classifier`` (480 scenes, ~9 min on one core: 529 s measured).
"""

from __future__ import annotations

import numpy as np

from grasp_models.language.shape_classifier import CHECKPOINT, train
from grasp_models.language.shape_descriptor import shape_descriptor
from grasp_models.language.shape_grounding import colour_objects, relative_colour_match
from graspenvs.proposals import object_point_indices


def collect(scenes: int, seed: int, num_objects: tuple[int, ...] = (8, 15)) -> tuple[np.ndarray, list[str]]:
    """Descriptors and seen categories of the objects in ``scenes`` seen pick scenes (seeds ``seed``,
    ``seed + 1``, …; object counts cycle through ``num_objects``), each from the points that the
    grounding (:func:`~grasp_models.language.shape_grounding.disambiguate_reference`) would use: the full
    camera cloud's points on the object (simulator segmentation) that match the object's own colour
    name, thinned and split as :func:`~grasp_models.language.shape_grounding.colour_objects` does (the
    largest blob)."""
    import gymnasium as gym
    from tqdm import tqdm

    import graspenvs  # noqa: F401 — registers the envs

    envs = {n: gym.make("graspenvs/ClutterPick-v0", split="seen", num_objects=n) for n in num_objects}
    x, y = [], []
    for s in tqdm(range(scenes), desc="shape descriptors", unit="scene"):
        env = envs[num_objects[s % len(num_objects)]]
        obs, _ = env.reset(seed=seed + s)
        keep = object_point_indices(obs)
        xyz, seg = obs["points"][keep].astype(np.float64), obs["segmentation"][keep]
        for i, spec in enumerate(env.unwrapped.specs):
            if not spec.colours:
                continue
            match = relative_colour_match(obs["rgb"][keep], spec.colours[0])
            blobs = colour_objects(xyz, np.where(seg == i, match, 0.0))
            if blobs:
                x.append(shape_descriptor(xyz[max(blobs, key=len)]))
                y.append(spec.category)
    for env in envs.values():
        env.close()
    return np.stack(x), y


def main(argv: list[str] | None = None) -> None:
    import argparse
    import time

    ap = argparse.ArgumentParser(description="Collect seen-object shape descriptors and fit the shape classifier.")
    ap.add_argument("--scenes", type=int, default=480, help="seen pick scenes (the last quarter is held out)")
    ap.add_argument("--seed", type=int, default=700000, help="scene seed for the first scene")
    ap.add_argument("--out", default=str(CHECKPOINT), help="classifier file (JSON)")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    x, y = collect(args.scenes, args.seed)
    n_fit = round(0.75 * len(x))
    held = train(x[:n_fit], y[:n_fit])
    proba = held.predict_proba(x[n_fit:])
    truth = np.array([held.categories.index(t) if t in held.categories else -1 for t in y[n_fit:]])
    acc = float(np.mean(proba.argmax(1) == truth))
    nll = float(-np.mean(np.log(np.where(truth >= 0, proba[np.arange(len(truth)), truth], 0.0) + 1e-12)))
    clf = train(x, y)
    meta = {"scenes": args.scenes, "seed": args.seed, "objects": len(x), "held_out_accuracy": round(acc, 3),
            "held_out_nll": round(nll, 3),
            "command": "python -m grasp_models.language.fit_shape_classifier " + " ".join(argv or [])}
    clf.save(args.out, meta)
    print(f"{len(x)} objects, {len(clf.categories)} seen categories; held-out accuracy (fit on the first 75 %) "
          f"{acc:.3f}, mean negative log-likelihood {nll:.3f}; {time.perf_counter() - t0:.0f} s → {args.out}")


if __name__ == "__main__":
    main()
