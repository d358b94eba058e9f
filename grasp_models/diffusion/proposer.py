"""DiffusionProposer: the trained split-latent diffusion model behind the common proposer interface.

``propose`` (world frame, metres, quaternions wxyz, TCP +z approach / +y closing as in
:mod:`graspenvs.grasp_set`):

1. sample the model input (768 object + 256 table points, :func:`.points.sample_model_points`) with ``rng``;
2. encode (frozen h_fixed), DDIM-sample h_diffused (5 steps), predict per-point graspability;
3. draw ``num_anchors`` anchors among the object points with probability ∝ graspability² (``rng``) —
   with a segmentation, normalised per object so every object gets about the same share of anchors
   (``balance_objects``; the model's graspability otherwise piles the anchors onto the two or three
   easiest objects, and an instructed object with a harder shape gets none);
4. DDIM-sample ``samples_per_anchor`` local latents per anchor (5 steps), shift them by the harmonic
   field, decode a grasp + quality each;
5. keep grasps inside the action box, with the hand above the table, no cloud point inside the
   :class:`~grasp_models.panda_hand.PandaHandModel` boxes and ≥ ``min_points_in_grasp`` cloud points
   between the pads — each grasp is first re-centred on the points between its pads with its opening
   set to their extent + 1 cm (width refinement), and a colliding grasp may be moved back along its
   approach by up to 2 cm (depth refinement); a grasp that fails at its sampled opening is tried once
   more opened to the widest and closed onto the points (opening fallback);
6. re-score each kept grasp with the model's quality head on its re-encoded latent; greedy NMS (with a
   segmentation and ``balance_objects``, a first pass gives each object ⌈K / #objects⌉ slots,
   :func:`~grasp_models.grasp_ops.grasp_nms`); the top ``num_grasps`` by that predicted quality.

All randomness flows from ``rng`` (one seed for torch is drawn from it), so the same inputs and rng
give the same GraspSet, and different rngs give different sets.

**Language-conditioned checkpoints** (``diffusion_lang_v1.pt``, registry name ``diffusion-lang``; see
:mod:`.model`): ``propose`` then needs the instruction (:attr:`uses_instruction` tells
:func:`graspenvs.proposals.propose_for_phase` to pass it), the h_diffused sample uses negative-prompt
guidance (``guidance`` w), the anchors are drawn ∝ (graspability × target probability)² over the
whole scene (no per-object balance: the model's target head is what puts them on the instructed
objects), and a grasp's score is its predicted quality × the target probability of its anchor, i.e.
≈ P(lifted and an instructed object), so ``top_score`` on these proposals follows the instruction.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from grasp_models.diffusion.checkpoint import DEFAULT_CHECKPOINT, load_checkpoint
from grasp_models.diffusion.dataset import knn_graph, text_inputs
from grasp_models.diffusion.points import decode_grasps, encode_grasps, sample_model_points
from grasp_models.grasp_ops import grasp_nms, majority_object_ids
from grasp_models.panda_hand import PAD_HALF_X, PAD_Z_MAX, PAD_Z_MIN, HandPairs, PandaHandModel, local_planes
from grasp_models.pointcloud import above_table, validate_point_attributes, validate_points, voxel_downsample
from graspenvs.grasp_primitive import WORKSPACE_HIGH, WORKSPACE_LOW
from graspenvs.grasp_set import PANDA_MAX_WIDTH, GraspSet
from graspenvs.table import TABLE_Z
from graspenvs.threads import compute_threads

FILTER_CHUNK = 64    # candidates per dense collision test
FILTER_SURPLUS = 2   # stop testing once this many × num_grasps candidates passed
OPEN_FALLBACK = ("always", "focused", "never")


class DiffusionProposer:
    """Grasp proposals sampled from the diffusion grasp model.

    The defaults are the ``diffusion-raw`` preset's (:mod:`grasp_models.presets`), except the bare ones
    marked below (and in ``grasp_models.presets.DiffusionStage``).

    Args:
        checkpoint: model file (bare default None: the shipped ``grasp_models/checkpoints/diffusion_v2.pt``;
            ``diffusion_v1.pt`` is its ablation without the randomised training shapes).
        num_grasps: K, the most grasps returned.
        num_anchors: anchor points sampled per scene (None: the checkpoint config's value).
        samples_per_anchor, ddim_steps_global, ddim_steps_local: sampling budget (bare default None: the
            checkpoint config's ``inference`` block).
        voxel_size: metres, downsampling of the collision cloud.
        collision_padding: metres added around the hand boxes for the collision test.
        min_points_in_grasp: cloud points required between the pads.
        table_clearance: every hand box must stay this far (m) above the table.
        padded_table_test: the table test uses the hand boxes padded by ``collision_padding`` (True), or
            the bare boxes as :class:`~grasp_models.constraints.GraspConstraints` does (False). The padded
            test keeps tilted fingertips ``collision_padding`` further up; the models were tuned with it.
        nms_distance, nms_angle_deg: two grasps closer than both are duplicates (m, degrees).
        retreats: metres a colliding candidate may be moved back along its approach (depth refinement);
            ``(0.0,)`` disables it.
        refine_width: re-centre each grasp on the points between its pads and set its opening to their
            extent + ``width_margin`` (metres) before the collision test.
        open_fallback: when a grasp that fails every test at its sampled opening is tried again from the
            widest opening (re-centred and closed onto the points between the pads as above):
            ``"always"`` (default), ``"focused"`` (only in calls with ``anchor_objects``, i.e. the
            evaluator-guided second round on the objects whose grasps scored poorly) or ``"never"``
            (the trade-off, time per call against grasps on flat objects, is in docs/results.md).
        rescore: score each kept grasp by re-encoding it and running the quality head on it
            (:meth:`DiffusionGraspModel.grasp_quality`); False keeps the quality decoded with the sample.
        anchors_per_focus_object: anchors per object when ``propose`` gets ``anchor_objects`` (at most
            ``num_anchors`` in all).
        balance_objects: with a segmentation, spread anchors and NMS slots evenly over the objects
            (steps 3 and 6); False: anchors ∝ graspability² over the whole scene, plain NMS. Bare
            default (None): True for an unconditioned checkpoint, False for a language-conditioned one.
        guidance: negative-prompt guidance weight w of a language-conditioned checkpoint (0: none;
            LGrasp6D's range is 0.2–0.5); ignored by an unconditioned one.
        seed: seed of the default rng (used when ``propose`` gets none).
        threads: torch intra-op and numpy BLAS threads while proposing (None leaves them alone); 1 by
            default: rollouts run one simulator per worker process, and more threads oversubscribe the cores.
    """

    def __init__(self, checkpoint: str | Path | None = None, num_grasps: int = 64, *,
                 num_anchors: int | None = 256, samples_per_anchor: int | None = None,
                 ddim_steps_global: int | None = None, ddim_steps_local: int | None = None,
                 voxel_size: float = 0.004, collision_padding: float = 0.003, min_points_in_grasp: int = 10,
                 table_clearance: float = 0.002, padded_table_test: bool = True, nms_distance: float = 0.01,
                 nms_angle_deg: float = 20.0,
                 retreats: tuple[float, ...] = (0.0, 0.01, 0.02), refine_width: bool = True,
                 width_margin: float = 0.01, open_fallback: str = "always", rescore: bool = True, anchors_per_focus_object: int = 32,
                 balance_objects: bool | None = None, guidance: float = 0.5, seed: int = 0,
                 threads: int | None = 1) -> None:
        if num_grasps < 1:
            raise ValueError(f"num_grasps must be ≥ 1, got {num_grasps}")
        self.checkpoint = DEFAULT_CHECKPOINT if checkpoint is None else Path(checkpoint)
        self.model, self.meta = load_checkpoint(self.checkpoint)
        inf = dict(self.model.config["inference"])
        for k, v in (("num_anchors", num_anchors), ("samples_per_anchor", samples_per_anchor),
                     ("ddim_steps_global", ddim_steps_global), ("ddim_steps_local", ddim_steps_local)):
            if v is not None:
                if int(v) < 1:
                    raise ValueError(f"{k} must be ≥ 1, got {v}")
                inf[k] = int(v)
        self.model.config["inference"] = inf
        self.num_anchors, self.samples_per_anchor = inf["num_anchors"], inf["samples_per_anchor"]
        self.ddim_steps_global, self.ddim_steps_local = inf["ddim_steps_global"], inf["ddim_steps_local"]
        self.num_grasps = int(num_grasps)
        self.voxel_size = float(voxel_size)
        self.collision_padding = float(collision_padding)
        self.hand = PandaHandModel(include_wrist=True, padding=self.collision_padding)
        self.padded_table_test = bool(padded_table_test)
        self._table_hand = self.hand if self.padded_table_test else PandaHandModel(include_wrist=True)
        self.min_points_in_grasp = int(min_points_in_grasp)
        self.table_clearance = float(table_clearance)
        self.nms_distance, self.nms_angle_deg = float(nms_distance), float(nms_angle_deg)
        self.nms_cos = float(np.cos(np.deg2rad(nms_angle_deg)))
        self.retreats = tuple(sorted(float(r) for r in retreats))
        self.refine_width, self.width_margin = bool(refine_width), float(width_margin)
        if open_fallback not in OPEN_FALLBACK:
            raise ValueError(f"open_fallback must be one of {OPEN_FALLBACK}, got {open_fallback!r}")
        self.open_fallback = open_fallback
        self.rescore = bool(rescore)
        self.uses_instruction = self.model.text_conditioned
        # conditioned checkpoints: segmentation id → mean target probability of its points, last call
        self.last_object_target: dict[int, float] = {}
        self.balance_objects = (not self.uses_instruction) if balance_objects is None else bool(balance_objects)
        self.guidance = float(guidance)
        if not np.isfinite(self.guidance) or self.guidance < 0:
            raise ValueError(f"guidance must be a finite weight ≥ 0, got {guidance}")
        self.anchors_per_focus_object = int(anchors_per_focus_object)
        if not self.retreats or self.retreats[0] < 0:
            raise ValueError(f"retreats must be non-negative metres, got {retreats}")
        self.seed = int(seed)
        self.threads = threads

    def propose(self, points: np.ndarray, normals: np.ndarray | None = None,
                segmentation: np.ndarray | None = None, rng: np.random.Generator | None = None,
                colors: np.ndarray | None = None, anchor_objects: np.ndarray | None = None,
                instruction: str | None = None) -> GraspSet:
        """Up to ``num_grasps`` grasps for a world-frame cloud, sorted by predicted quality (descending).

        Args:
            points: (N, 3) world points, metres (table points included).
            normals: unused (the model needs none); accepted for the shared proposer signature.
            segmentation: optional (N,) int object ids (−1 = not an object); only used for ``object_ids``.
            rng: random generator; default ``np.random.default_rng(self.seed)``.
            colors: optional (N, 3) uint8 RGB per point (the colour condition c; mid-grey when None).
            anchor_objects: optional segmentation ids: draw the anchors only on these objects' points
                (needs ``segmentation``; the whole scene stays the model's input and the collision
                cloud). :class:`~grasp_models.evaluated_proposer.EvaluatedProposer` uses it to sample again on the
                objects whose grasps the evaluator rates poorly.
            instruction: the pick instruction (clause) — required by a language-conditioned
                checkpoint, ignored by an unconditioned one.

        Returns:
            A :class:`GraspSet` with scores = predicted lift-and-hold probability; ``object_ids`` = the
            majority segmentation id of the object points between the pads (−1 without a segmentation).
        """
        pts = validate_points(points)
        segmentation, colors = validate_point_attributes(len(pts), segmentation, colors)
        if anchor_objects is not None and segmentation is None:
            raise ValueError("anchor_objects needs a segmentation")
        if self.uses_instruction and not (isinstance(instruction, str) and instruction.strip()):
            raise ValueError("this diffusion checkpoint is language-conditioned: propose(..., instruction=<the "
                             f"pick instruction>) needs a non-empty string, got {instruction!r}")
        if self.uses_instruction and segmentation is None:
            raise ValueError("a language-conditioned diffusion checkpoint needs the segmentation (its target "
                             "head pools point features per object): propose(..., segmentation=...)")
        rng = np.random.default_rng(self.seed) if rng is None else rng
        cfg = self.model.config
        mp = sample_model_points(pts, colors, rng, cfg["num_object_points"], cfg["num_table_points"])
        if mp is None:
            return GraspSet.empty()
        x = torch.from_numpy(mp.features())[None]
        nbrs = torch.from_numpy(knn_graph(x[0, :, :3].numpy(), cfg["graph_k"]))[None]
        torch_seed = int(rng.integers(0, 2**62))
        m = cfg["inference"]["num_anchors"]
        if anchor_objects is not None:
            m = min(m, self.anchors_per_focus_object * len(np.unique(anchor_objects)))
        balance = self.balance_objects and segmentation is not None
        point_object = segmentation[mp.index] if segmentation is not None else None

        if anchor_objects is not None and not np.isin(point_object[~mp.is_table], np.asarray(anchor_objects)).any():
            return GraspSet.empty()

        def choose(graspability: np.ndarray, is_table: np.ndarray) -> np.ndarray:
            obj = np.flatnonzero(~is_table)
            if anchor_objects is not None:
                obj = obj[np.isin(point_object[obj], np.asarray(anchor_objects))]
            w = graspability[obj] ** 2 + 1e-9
            if balance:  # equal probability mass per object, ∝ graspability² within it
                _, inv = np.unique(point_object[obj], return_inverse=True)
                w = w / np.bincount(inv, weights=w)[inv]
            return obj[rng.choice(len(obj), size=min(m, len(obj)), replace=False, p=w / w.sum())]

        text = ({k: torch.from_numpy(v)[None] for k, v in text_inputs(mp, instruction, point_object).items()}
                if self.uses_instruction else None)
        with compute_threads(self.threads):
            out = self.model.sample(x, nbrs, torch_seed, choose, text=text, guidance=self.guidance)
        rot, off, width = decode_grasps(out["grasps"])
        anchors = out["anchors"].numpy()
        rot = rot.double().numpy()
        pos = mp.xyz[anchors] + off.double().numpy()
        width = np.clip(width.double().numpy(), 0.01, PANDA_MAX_WIDTH)
        score = out["quality"].double().numpy()
        fallback = self.open_fallback == "always" or (self.open_fallback == "focused" and anchor_objects is not None)
        with compute_threads(self.threads):
            keep, pos, width = self._filter(pts, pos, rot, width, score, open_fallback=fallback)
        rot, score = rot[keep], score[keep]
        if self.rescore and len(keep):
            # Score the refined grasps themselves (re-encoded), not the latents they were decoded from.
            anc = anchors[keep]
            vec = torch.from_numpy(encode_grasps(rot, pos, width, mp.xyz[anc]))
            score = self.model.grasp_quality(out["context"], torch.from_numpy(anc), vec).double().numpy()
        if self.uses_instruction:  # ≈ P(lifted) × P(the anchor lies on an instructed object)
            t_prob = out["target"].double().numpy()
            score = score * t_prob[anchors[keep]]
            obj = ~mp.is_table & (point_object >= 0)
            self.last_object_target = {int(o): float(t_prob[obj & (point_object == o)].mean())
                                       for o in np.unique(point_object[obj])}
        ids = majority_object_ids(pts, segmentation, pos, rot, width)
        sel = grasp_nms(pos, rot, score, self.num_grasps, self.nms_distance, self.nms_cos,
                        ids if balance else None)
        return GraspSet.from_matrices(pos[sel], rot[sel], width[sel], score[sel], ids[sel])

    # ------------------------------------------------------------------ filters
    def _filter(self, pts, pos, rot, width, score, open_fallback: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(indices, positions, widths) of grasps inside the action box, above the table, collision-free, with
        at least ``min_points_in_grasp`` cloud points between the pads.

        Width refinement (``refine_width``): the jaw is first re-centred along its closing axis on the
        cloud points between the pads, and its opening set to their extent + ``width_margin`` — sampled
        grasps are often a few mm off-centre or too narrow, and then a finger lands on the object.
        Depth refinement: a candidate whose hand collides is also tried moved back along its approach
        axis by each of ``retreats`` (metres, smallest first) — sampled TCPs tend to sit a few mm too deep
        (the palm then touches the object top); the support test keeps the contacts on the pads.
        Opening fallback (``open_fallback=True``): a candidate that fails at its sampled opening is tested once
        more from ``PANDA_MAX_WIDTH``, closed onto the points between the pads — the model's openings are
        rarely wider than 6.5 cm, and on a flat object that is only held whole (the unseen cross block,
        7 cm across) nearly every sampled opening puts a finger on an arm.
        Candidates are checked in descending score order, ``FILTER_CHUNK`` at a time, until
        ``FILTER_SURPLUS`` × ``num_grasps`` have passed (NMS then thins them). The hand-box test is the
        proposer's main cost: each chunk first keeps only the (candidate, point) pairs that may lie in
        the hand in any refined pose (:meth:`PandaHandModel.near_mask`, a small share of the pairs in a
        pile), and every finer test and per-candidate reduction runs on those pairs.
        """
        inside_box = np.all((pos >= WORKSPACE_LOW) & (pos <= WORKSPACE_HIGH), axis=1)
        above = above_table(pts)
        P, _, _ = voxel_downsample(pts[above], self.voxel_size)
        idx = np.flatnonzero(inside_box)
        idx = idx[np.argsort(-score[idx], kind="stable")]
        if len(idx) == 0 or len(P) == 0:
            return idx[:0], pos[:0], width[:0]
        P32 = P.astype(np.float32)
        PT = np.ascontiguousarray(P32.T)
        out_i: list[np.ndarray] = []
        out_p: list[np.ndarray] = []
        out_w: list[np.ndarray] = []
        n_pass = 0
        for s0 in range(0, len(idx), FILTER_CHUNK):
            sl = idx[s0: s0 + FILTER_CHUNK]
            c = len(sl)
            lx, ly, lz = local_planes(PT, pos[sl], rot[sl])                 # candidate-major (c, N) planes
            # Re-centring moves the jaw by at most half the widest opening along y; a retreat raises z.
            near = self.hand.near_mask(lx, ly, lz, y_shift=0.5 * PANDA_MAX_WIDTH, z_back=max(self.retreats))
            flat = np.flatnonzero(near)
            ci = flat // len(P32)                                             # candidate column of each pair
            x, y, z = lx.ravel()[flat], ly.ravel()[flat], lz.ravel()[flat]
            chosen = np.full(c, -1.0)
            pos_out, width_out = pos[sl].copy(), width[sl].astype(np.float64)
            for opening in (None, PANDA_MAX_WIDTH) if open_fallback else (None,):
                pending = chosen < 0
                if not pending.any():
                    break
                w0 = width[sl] if opening is None else np.full(c, opening)
                p_o, w_o, d_o = self._test_chunk(x, y, z, ci, pos[sl], rot[sl], w0, pending)
                found = d_o >= 0
                chosen[found], pos_out[found], width_out[found] = d_o[found], p_o[found], w_o[found]
            g = np.flatnonzero(chosen >= 0)
            out_i.append(sl[g])
            out_p.append(pos_out[g] - chosen[g, None] * rot[sl[g], :, 2])
            out_w.append(width_out[g])
            n_pass += len(g)
            if n_pass >= FILTER_SURPLUS * self.num_grasps:
                break
        return np.concatenate(out_i), np.concatenate(out_p), np.concatenate(out_w)

    def _test_chunk(self, x, y, z, ci, pos, rot, width, pending) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Width refinement and the retreat tests for one chunk of ``c`` candidates at openings ``width``.

        ``x, y, z`` are the TCP-frame coordinates of the (candidate, point) pairs near the hand, ``ci``
        each pair's candidate column, ascending (the pairs come candidate-major); only ``pending``
        candidates are tested. Returns the re-centred positions (before the retreat), the refined
        openings and the retreat that passed (−1: none).
        """
        c = len(pos)
        pos_c = pos.copy()
        w_c = width.astype(np.float32)
        ax = np.abs(x)
        if self.refine_width:
            # Centre the jaw on the cloud points between the pads and open it to their extent + margin.
            inside = (ax <= PAD_HALF_X) & (np.abs(y) < 0.5 * w_c[ci]) & (z >= PAD_Z_MIN) & (z <= PAD_Z_MAX)
            ci_in, y_in = ci[inside], y[inside]
            has = np.bincount(ci_in, minlength=c) >= self.min_points_in_grasp
            y_lo = np.full(c, np.inf, dtype=np.float32)
            y_hi = np.full(c, -np.inf, dtype=np.float32)
            if len(ci_in):  # ci ascending: each candidate's pairs are one run
                start = np.flatnonzero(np.r_[True, ci_in[1:] != ci_in[:-1]])
                y_lo[ci_in[start]] = np.minimum.reduceat(y_in, start)
                y_hi[ci_in[start]] = np.maximum.reduceat(y_in, start)
            with np.errstate(invalid="ignore"):  # candidates without points: inf − inf, masked by `has`
                dy = np.where(has, 0.5 * (y_lo + y_hi), 0.0).astype(np.float32)
            w_c = np.where(has, np.clip(y_hi - y_lo + self.width_margin, 0.01, PANDA_MAX_WIDTH), w_c)
            w_c = w_c.astype(np.float32)
            y = y - dy[ci]
            pos_c = pos_c + dy[:, None].astype(np.float64) * rot[:, :, 1]
        width_c = w_c.astype(np.float64)
        w_pair = w_c[ci]
        between = (ax <= PAD_HALF_X) & (np.abs(y) < 0.5 * w_pair)
        pairs = HandPairs(self.hand, x, y, w_pair)  # x / y box tests once; each retreat moves z only
        chosen = np.full(c, -1.0)
        pending = pending.copy()
        for d in self.retreats:
            cols = np.flatnonzero(pending)
            if len(cols) == 0:
                break
            p_d = pos_c[cols] - d * rot[cols, :, 2]
            ok = np.zeros(c, dtype=bool)
            ok[cols] = self._table_hand.min_world_z(p_d, rot[cols], width_c[cols]) >= TABLE_Z + self.table_clearance
            if not ok.any():
                continue
            zd = z + np.float32(d)  # moving the TCP back by d raises every point's local z by d
            hit_c = np.bincount(ci[pairs.hits(zd)], minlength=c) > 0
            n_in = np.bincount(ci[between & (zd >= PAD_Z_MIN) & (zd <= PAD_Z_MAX)], minlength=c)
            good = np.flatnonzero(ok & ~hit_c & (n_in >= self.min_points_in_grasp))
            chosen[good] = d
            pending[good] = False
        return pos_c, width_c, chosen
