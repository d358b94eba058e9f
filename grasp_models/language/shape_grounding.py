"""Zero-shot shape words: which of the objects that share the reference's colour has the named shape.

The A²-style policy finds a place reference by its colour (:func:`grasp_models.language.grounding.colour_match`)
and, for a seen label, by the words. An unseen reference such as "the cyan pyramid" beside a cyan
ring toy has the right colour twice, and its shape word was never trained on. A² grounds it with
CLIP; no vision-language model ships offline here, so we use a **convex combination of seen-class
embeddings** (ConSE; Norouzi et al., "Zero-Shot Learning by Convex Combination of Semantic
Embeddings", ICLR 2014):

1. **Shape descriptor** (:mod:`grasp_models.language.shape_descriptor`): 10 colour-free numbers of an
   object's observed points.
2. **Seen-category classifier** (:mod:`grasp_models.language.shape_classifier`): descriptor → the
   **seen** categories of the catalogue, trained on seen-split objects only. No unseen object or word
   is in its data.
3. **ConSE** (:func:`shape_scores`): an object's semantic vector is Σ_c p(c | object) · e(c) over its
   :data:`CONSE_TOP` most likely seen categories, e(c) the MiniLM embedding of the category name minus
   the mean over the categories; its **shape score** for a reference phrase is the cosine between
   that vector and the phrase's embedding without its colour word ("pyramid", "hex block"; the last word
   when the colour table's name is the whole phrase: "lemon", "green apple" → "apple"), both
   names inside the context :data:`NOUN_CONTEXT`.
4. **Use** (:func:`disambiguate_reference`): for a place clause whose reference names a colour and
   is *not* a seen label (:meth:`~grasp_models.language.grounding.SeenProjection.known_reference`), or
   any coloured reference with ``seen_labels`` (what the A²-style policy asks for by default,
   :func:`policies.alignment.policy.ground_clause`):
   the points whose colour matches are split into objects (connectivity within
   :data:`CLUSTER_RADIUS`, on the full camera cloud; the held object, near the TCP, and the robot,
   whose blobs start above :data:`MAX_OBJECT_BOTTOM`, are left out),
   and every object's colour-match features are
   multiplied by exp((score − best score) / :data:`SHAPE_TEMPERATURE`), so the colour match stays on
   the object whose shape fits the name best — when the best score shows the name relates to some
   seen category at all (:data:`SHAPE_MIN_SCORE`). Seen references (unless ``seen_labels``) and
   pick clauses are untouched.

No constant is fitted to the unseen split: the context sentence and the score floor come from 12
probe nouns of neither split, the others were set by hand (docs/results.md has the probes' figures,
docs/models.md the development history).
"""

from __future__ import annotations

import functools

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from grasp_models.language.grounding import (
    colour_match,
    grounded_text,
    normalise_text,
    parse_place_clause,
    seen_projection,
    without_colour_words,
)
from grasp_models.language.shape_classifier import ShapeClassifier, shipped_classifier
from grasp_models.language.shape_descriptor import shape_descriptor, voxel_thin
from grasp_models.language.text_embedding import embed_instruction, encode_texts
from graspenvs.proposals import object_point_indices

CLUSTER_RADIUS = 0.008     # m: colour-matching points closer than this belong to one object
MIN_OBJECT_POINTS = 20     # thinned points: smaller colour blobs are not objects (specks, edges)
COLOUR_THRESHOLD = 0.3     # relative colour match above which a point is "of the reference's colour"
HELD_RADIUS = 0.04         # m: an object with a point this close to the TCP is the held one, not a reference
MAX_OBJECT_BOTTOM = 0.15   # m: a blob whose lowest point is higher is the robot (its white / grey links in the
                           # place phase start well above this), not an object on the table
CONSE_TOP = 3              # seen categories mixed per object
# Context sentence around a category name and around the reference's noun phrase before MiniLM encodes
# them: single nouns embed poorly. Chosen on 12 everyday probe nouns that are in neither split's
# vocabulary (cube, tin, soda, flask, jar, brick, tumbler, pot, carton, crate, fruit, plate → the seen
# category a person would name; docs/results.md).
NOUN_CONTEXT = "a {} on the table"
# The shape evidence counts only when the best object's score reaches this: the 90th percentile of a
# probe noun's (centred) score with an unrelated category. A name no seen category relates to ("star")
# then leaves the colour match alone instead of following noise.
SHAPE_MIN_SCORE = 0.13
SHAPE_TEMPERATURE = 0.05   # cosine units: a 0.1 worse shape score keeps exp(−2) ≈ 14 % of the colour match


@functools.cache
def _category_embeddings(categories: tuple[str, ...]) -> np.ndarray:
    return encode_texts([NOUN_CONTEXT.format(c) for c in categories])


def shape_name(reference: str) -> str:
    """The reference phrase without its colour word ("teal cross block" → "cross block"); when the
    colour table's name is the whole phrase ("lemon", "banana", "green apple" are XKCD colours), its
    last word, the noun ("apple")."""
    return without_colour_words(reference) or normalise_text(reference).split()[-1]


def shape_scores(reference: str, descriptors: np.ndarray, classifier: ShapeClassifier | None = None) -> np.ndarray:
    """(N,) ConSE cosine between the reference phrase (its colour word removed) and each object (module doc)."""
    clf = classifier or shipped_classifier()
    proba = clf.predict_proba(descriptors)
    emb = _category_embeddings(clf.categories)                      # (C, 384)
    # centred on the categories' mean: the shared context would otherwise make a mixture of many
    # categories (an uncertain object) look closer to any phrase than one sure category
    centre = emb.mean(axis=0)
    emb = emb - centre
    top = np.argsort(-proba, axis=1, kind="stable")[:, :CONSE_TOP]
    keep = np.zeros_like(proba)
    np.put_along_axis(keep, top, np.take_along_axis(proba, top, 1), 1)
    vec = keep @ emb
    vec /= np.linalg.norm(vec, axis=1, keepdims=True).clip(1e-9)
    u = embed_instruction(NOUN_CONTEXT.format(shape_name(reference))) - centre
    return vec @ (u / max(float(np.linalg.norm(u)), 1e-9))


def relative_colour_match(rgb: np.ndarray, text: str) -> np.ndarray:
    """(N,) relative colour match (:func:`~grasp_models.language.grounding.colour_match`) of uint8 colours."""
    return colour_match(np.asarray(rgb, np.float32) / 255.0, np.ones(len(rgb), np.float32), text)[:, 1]


def colour_objects(xyz: np.ndarray, match: np.ndarray) -> list[np.ndarray]:
    """Objects of the reference's colour in a cloud: index arrays into ``xyz`` (N, 3) of the points
    with relative colour match ``match`` (N,) ≥ :data:`COLOUR_THRESHOLD`, thinned to
    :data:`~grasp_models.language.shape_descriptor.VOXEL`,
    split by connectivity (:data:`CLUSTER_RADIUS`); blobs under :data:`MIN_OBJECT_POINTS` dropped."""
    cand = np.flatnonzero(match >= COLOUR_THRESHOLD)
    cand = cand[voxel_thin(xyz[cand])]
    if len(cand) < MIN_OBJECT_POINTS:
        return []
    pairs = cKDTree(xyz[cand]).query_pairs(CLUSTER_RADIUS, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(cand), len(cand)))
    _, comp = connected_components(graph, directed=False)
    out = [cand[comp == c] for c in range(comp.max() + 1)]
    return [o for o in out if len(o) >= MIN_OBJECT_POINTS]


def reference_objects(text: str, obs: dict) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
    """The candidate references of ``text``'s colour in the env observation ``obs`` (module doc, step 4):
    ``(keep, xyz, objects)`` — the indices of the cloud's object points, their positions (m, world) and
    one index array into ``xyz`` per colour blob, without the held object (near the TCP) and the robot
    (blobs starting above :data:`MAX_OBJECT_BOTTOM`)."""
    keep = object_point_indices(obs)
    xyz = np.asarray(obs["points"][keep], np.float64)
    match = relative_colour_match(obs["rgb"][keep], text)
    tcp = np.asarray(obs["tcp_pose"][:3], np.float64)
    objects = [o for o in colour_objects(xyz, match)
               if np.linalg.norm(xyz[o] - tcp, axis=1).min() > HELD_RADIUS and xyz[o, 2].min() <= MAX_OBJECT_BOTTOM]
    return keep, xyz, objects


def grounded_observation(text: str, obs: dict, points: np.ndarray, point_mask: np.ndarray,
                         seen_labels: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """:func:`~grasp_models.language.grounding.grounded_text` for a policy that also has the env's full
    camera cloud ``obs``: the colour match of a coloured place reference that is not a seen label (or
    of any coloured place reference, ``seen_labels=True``) is kept on the object whose shape fits its
    name (:func:`disambiguate_reference`)."""
    instruction, colour = grounded_text(text, points, point_mask)
    return instruction, disambiguate_reference(text, obs, points, point_mask, colour, seen_labels)


def disambiguate_reference(text: str, obs: dict, points: np.ndarray, point_mask: np.ndarray,
                           colour: np.ndarray, seen_labels: bool = False) -> np.ndarray:
    """``colour`` (M, 2) of the sampled ``points`` (M, 6) with the colour match kept on the object whose
    shape fits a coloured place reference best (module doc, step 4); unchanged otherwise.

    ``obs`` is the env's observation (``points``, ``rgb``, ``valid``: the full camera cloud).
    ``seen_labels``: also for references that are seen labels ("the green banana" beside a green
    block), whose nouns are seen categories of the shape classifier; False leaves those to the network.
    """
    place = parse_place_clause(text)
    if place is None or not colour.any():
        return colour
    reference = place[2]
    if not seen_labels and seen_projection().known_reference(reference):
        return colour
    _, xyz, objects = reference_objects(text, obs)
    if len(objects) < 2:
        return colour
    scores = shape_scores(reference, np.stack([shape_descriptor(xyz[o]) for o in objects]))
    if scores.max() < SHAPE_MIN_SCORE:
        return colour
    factor = np.exp((scores - scores.max()) / SHAPE_TEMPERATURE)
    # every sampled point takes the factor of the object it lies on (nearest thinned point within reach)
    owner = np.concatenate([np.full(len(o), i) for i, o in enumerate(objects)])
    tree = cKDTree(xyz[np.concatenate(objects)])
    dist, nearest = tree.query(np.asarray(points[:, :3], np.float64), distance_upper_bound=CLUSTER_RADIUS)
    hit = np.isfinite(dist) & (np.asarray(point_mask) > 0.5)
    out = colour.copy()
    out[hit] *= factor[owner[nearest[hit]]][:, None].astype(out.dtype)
    return out
