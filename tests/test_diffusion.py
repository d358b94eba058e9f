"""The diffusion grasp model: tiny training, checkpoint errors, proposer on a real observation, labelling."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from grasp_models.diffusion.checkpoint import DEFAULT_CHECKPOINT, VERSION, load_checkpoint, save_checkpoint
from grasp_models.diffusion.dataset import make_samples
from grasp_models.diffusion.model import DiffusionGraspModel
from grasp_models.diffusion.train import load_config, train
from graspenvs.grasp_primitive import WORKSPACE_HIGH, WORKSPACE_LOW

FIXTURE = Path(__file__).with_name("data") / "diffusion_scene.npz"
# A much smaller model than config.json, so the tiny run takes seconds.
TINY = {"num_object_points": 192, "num_table_points": 64, "patches": 32, "tokens": 8, "k1": 12, "k2": 4,
        "patch_dim": 32, "token_dim": 48, "fixed_dim": 48, "colour_dim": 16, "diffused_dim": 16, "local_dim": 16,
        "point_dim": 32, "gcd_hidden": 64, "gcd_depth": 2, "lcd_hidden": 48, "lcd_depth": 1, "vae_hidden": 64}


def _fixture_scene() -> dict[str, np.ndarray]:
    with np.load(FIXTURE) as z:
        return {k: z[k] for k in z.files}


pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def tiny_run():
    torch.manual_seed(0)
    cfg = load_config(**TINY)
    samples = make_samples([_fixture_scene()], cfg, per_scene=6, seed=0)
    log: list[dict] = []
    model, summary = train(samples, cfg, mae_steps=40, steps=80, batch=6, grasps=24, seed=0,
                           log=log.append, log_every=1)
    return model, summary, log


def test_tiny_training_losses_finite_and_decreasing(tiny_run):
    _, summary, log = tiny_run
    mae = [r for r in log if r["stage"] == "mae"]
    diff = [r for r in log if r["stage"] == "diffusion"]
    assert len(mae) == 40 and len(diff) == 80
    for r in diff:
        assert all(np.isfinite(r[k]) for k in ("total", "gcd", "lcd", "harm", "elbo"))
    assert all(np.isfinite(r["chamfer"]) and np.isfinite(r["contrastive"]) for r in mae)

    def mean(rows, key, sl):
        return float(np.mean([r[key] for r in rows[sl]]))

    assert mean(mae, "chamfer", slice(-10, None)) < mean(mae, "chamfer", slice(0, 10))
    assert mean(diff, "total", slice(-15, None)) < 0.9 * mean(diff, "total", slice(0, 15))
    assert mean(diff, "recon", slice(-15, None)) < mean(diff, "recon", slice(0, 15))
    assert summary["steps"] == 80 and summary["mae_steps"] == 40


def test_encoder_frozen_after_pretraining(tiny_run):
    model, _, _ = tiny_run
    assert not any(p.requires_grad for p in model.encoder.parameters())
    assert all(p.requires_grad for p in model.gcd.parameters())


@pytest.mark.parametrize("mode,lcd,hgf", [("single", True, True), ("fixed_only", True, False),
                                          ("diffused_only", False, True)])
def test_ablation_switches_train(mode, lcd, hgf):
    cfg = load_config(**TINY, latent_mode=mode, use_lcd=lcd, use_hgf=hgf)
    samples = make_samples([_fixture_scene()], cfg, per_scene=2, seed=1)
    model, summary = train(samples, cfg, mae_steps=2, steps=3, batch=2, grasps=8, seed=0)
    assert np.isfinite(summary["final_losses"]["total"])
    assert (model.gcd is None) == (mode == "fixed_only")
    if not hgf:
        assert summary["final_losses"]["harm"] == 0.0
    if not lcd:
        assert summary["final_losses"]["lcd"] == 0.0


def test_checkpoint_roundtrip_and_clear_errors(tiny_run, tmp_path):
    model, _, _ = tiny_run
    path = tmp_path / "m.pt"
    save_checkpoint(path, model, {"note": "tiny"})
    loaded, meta = load_checkpoint(path)
    assert meta["note"] == "tiny"
    for (k, a), (_, b) in zip(model.state_dict().items(), loaded.state_dict().items()):
        assert torch.equal(a, b), k

    with pytest.raises(FileNotFoundError, match="regenerate"):
        load_checkpoint(tmp_path / "missing.pt")
    truncated = tmp_path / "truncated.pt"
    truncated.write_bytes(path.read_bytes()[: 2000])
    with pytest.raises(RuntimeError, match="corrupt"):
        load_checkpoint(truncated)
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"not a checkpoint at all")
    with pytest.raises(RuntimeError, match="corrupt"):
        load_checkpoint(garbage)
    other = tmp_path / "other.pt"
    torch.save({"weights": torch.zeros(3)}, other)
    with pytest.raises(ValueError, match="not a diffusion grasp checkpoint"):
        load_checkpoint(other)
    payload = torch.load(path, weights_only=True)
    payload["version"] = VERSION + 1
    torch.save(payload, tmp_path / "future.pt")
    with pytest.raises(ValueError, match="format version"):
        load_checkpoint(tmp_path / "future.pt")
    payload = torch.load(path, weights_only=True)
    name = next(iter(payload["state_dict"]))
    payload["state_dict"][name] = payload["state_dict"][name] + 1.0
    torch.save(payload, tmp_path / "edited.pt")
    with pytest.raises(RuntimeError, match="SHA-256"):
        load_checkpoint(tmp_path / "edited.pt")


def test_shipped_checkpoint_is_small_and_loads():
    assert DEFAULT_CHECKPOINT.stat().st_size <= 20e6
    model, meta = load_checkpoint()
    assert isinstance(model, DiffusionGraspModel)
    assert meta["steps"] > 0 and meta["data"]["split"] == "seen"


@pytest.fixture(scope="module")
def observation(small_env):
    obs, _ = small_env.reset(seed=11)
    v = obs["valid"] > 0
    return obs["points"][v], obs["segmentation"][v], obs["rgb"][v], len(small_env.unwrapped.objects)


def _propose(proposer, observation, seed):
    pts, seg, rgb, _ = observation
    return proposer.propose(pts, segmentation=seg, rng=np.random.default_rng(seed), colors=rgb)


@pytest.fixture(scope="module", params=["diffusion-raw", "diffusion"])
def proposer(request):
    """The raw model, and the composed proposer (its samples → filter → refinement → evaluator)."""
    from grasp_models.registry import make_proposer

    return make_proposer(request.param, num_grasps=32)


def test_proposer_valid_graspset_on_env_observation(proposer, observation):
    g = _propose(proposer, observation, 0)
    n_obj = observation[3]
    assert 0 < len(g) <= 32
    assert g.positions.shape == (len(g), 3) and g.quats_wxyz.shape == (len(g), 4)
    for arr in (g.positions, g.quats_wxyz, g.widths, g.scores):
        assert np.all(np.isfinite(arr))
    np.testing.assert_allclose(np.linalg.norm(g.quats_wxyz, axis=1), 1.0, atol=1e-6)
    assert np.all(g.positions >= WORKSPACE_LOW) and np.all(g.positions <= WORKSPACE_HIGH)
    assert np.all((g.widths > 0) & (g.widths <= 0.08))
    assert np.all(np.diff(g.scores) <= 0) and np.all((g.scores >= 0) & (g.scores <= 1))
    assert np.all((g.object_ids >= -1) & (g.object_ids < n_obj)) and np.any(g.object_ids >= 0)
    # The hand boxes hold no object point (the proposer's own collision filter, re-checked densely).
    from grasp_models.panda_hand import PandaHandModel

    pts = observation[0]
    hits = PandaHandModel(include_wrist=True).count_collisions(pts[pts[:, 2] > 0.008], g.positions, g.rotations,
                                                               g.widths)
    assert np.mean(hits == 0) >= 0.9


def test_proposer_deterministic_given_rng_and_diverse_across_rngs(proposer, observation):
    a, b, c = (_propose(proposer, observation, s) for s in (3, 3, 4))
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.quats_wxyz, b.quats_wxyz)
    np.testing.assert_array_equal(a.scores, b.scores)
    assert len(a) != len(c) or not np.allclose(a.positions, c.positions)


def test_grasp_labels_are_deterministic_given_the_scene_seed(small_env):
    from grasp_models.antipodal import AntipodalProposer
    from graspenvs.physics_labels import label_grasps

    # Labels are a deterministic function of the scene seed: every reset rebuilds the scene, and the
    # same restore / execute sequence then runs in PhysX. (Labelling the same grasps a second time in
    # the same scene is not bit-identical: PhysX keeps contact caches across a state restore.)
    base = small_env.unwrapped
    labels = []
    for _ in range(2):
        obs, _ = small_env.reset(seed=4)
        v = obs["valid"] > 0
        grasps = AntipodalProposer(num_grasps=8).propose(obs["points"][v], segmentation=obs["segmentation"][v])[:4]
        labels.append(label_grasps(base, base.get_state_dict(), grasps))
    first, second = labels
    np.testing.assert_array_equal(first[0], second[0])
    np.testing.assert_array_equal(first[1], second[1])
    assert (first[0] >= 0).any()  # at least one lift, so the test is not vacuous


def test_candidate_perturbations_and_random_grasps_are_valid():
    from grasp_models.labelled_scenes import perturb, random_grasps

    scene = _fixture_scene()
    rng = np.random.default_rng(0)
    pts, seg = scene["points"].astype(np.float64), scene["segmentation"].astype(np.int64)
    rnd = random_grasps(pts, seg, 50, rng)
    assert len(rnd) == 50 and np.all(rnd.object_ids >= 0)
    assert np.all(rnd.approach_dirs[:, 2] <= -0.2 + 1e-9)
    pert = perturb(rnd, rng)
    np.testing.assert_allclose(np.linalg.norm(pert.quats_wxyz, axis=1), 1.0, atol=1e-9)
    assert np.all((pert.widths >= 0.01) & (pert.widths <= 0.08))
    moved = np.linalg.norm(pert.positions - rnd.positions, axis=1)
    assert 0.005 < np.median(moved) < 0.03  # N(0, 1 cm) per axis → median norm ≈ 1.5 cm


def _flat_cross_cloud(arm_length: float = 0.07, arm_width: float = 0.023, height: float = 0.022,
                      step: float = 0.002) -> np.ndarray:
    """Surface points of a flat plus-shaped block centred on the origin (the unseen teal cross block)."""
    g = np.arange(-arm_length / 2, arm_length / 2 + 1e-9, step)
    xx, yy = np.meshgrid(g, g)
    on = (np.abs(xx) <= arm_width / 2) | (np.abs(yy) <= arm_width / 2)
    top = np.stack([xx[on], yy[on], np.full(on.sum(), height)], 1)
    sides = [np.stack([xx[on], yy[on], np.full(on.sum(), z)], 1) for z in np.arange(step, height, 3 * step)]
    return np.concatenate([top, *sides])


def test_opening_fallback_finds_the_whole_object_grasp_on_a_flat_cross():
    """A top-down grasp across the cross's centre, sampled 5 cm open: re-centred and closed onto the
    points between its pads it is 6 cm open and a finger lands on the arm (3.5 cm from the centre);
    tried again from the widest opening it straddles the whole arm and passes."""
    from grasp_models.diffusion.proposer import DiffusionProposer
    from graspenvs.grasp_set import frame_from_axes

    prop = DiffusionProposer(num_grasps=8)
    pts = _flat_cross_cloud() + np.array([0.05, 0.0, 0.0])
    pos = np.array([[0.05, 0.0, 0.014]])
    rot = frame_from_axes(np.array([0.0, 0.0, -1.0]), np.array([1.0, 0.0, 0.0]))[None]
    keep, _, _ = prop._filter(pts, pos, rot, np.array([0.05]), np.array([1.0]), open_fallback=False)
    assert len(keep) == 0
    keep, p, w = prop._filter(pts, pos, rot, np.array([0.05]), np.array([1.0]), open_fallback=True)
    assert list(keep) == [0]
    assert w[0] >= 0.075 and abs(p[0, 0] - 0.05) < 0.003  # opened to the arm's 7 cm + margin, centred on it
    with pytest.raises(ValueError, match="open_fallback"):
        DiffusionProposer(open_fallback="sometimes")


def test_local_denoiser_shares_one_timestep_conditioning_without_changing_the_values():
    """Sampling gives every latent the same t: its conditioning is computed once and broadcast, which must
    equal the per-latent computation (training's path, one t per latent)."""
    from grasp_models.diffusion import lcd

    torch.manual_seed(0)
    den = lcd.LocalDenoiser(latent_dim=8, point_dim=12, hidden=32, depth=2)
    for blk in den.blocks:  # the trained modulation is non-zero (it starts at zero)
        torch.nn.init.normal_(blk.mod.weight, std=0.2)
    x, feat, tokens = torch.randn(1, 40, 8), torch.randn(1, 40, 12), torch.randn(1, 6, 32)
    t = torch.full((1, 40), 37, dtype=torch.long)
    with torch.no_grad():
        shared = den(x, t, feat, tokens)
        per_latent = den(x, t.clone().index_fill_(1, torch.tensor([0]), 38), feat, tokens)  # not uniform
        old, lcd.UNIFORM_ROWS = lcd.UNIFORM_ROWS, 10**9  # the per-latent path for the same uniform t
        try:
            reference = den(x, t, feat, tokens)
        finally:
            lcd.UNIFORM_ROWS = old
    assert torch.allclose(shared, reference, atol=1e-6, rtol=0)
    assert not torch.allclose(per_latent[:, :1], reference[:, :1], atol=1e-4)  # t does condition the output
    assert torch.allclose(per_latent[:, 1:], reference[:, 1:], atol=1e-6, rtol=0)
