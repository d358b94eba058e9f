"""LieGrasPFormer: se(3) maps, the Gaussian quality target, training, the proposer and its checkpoints."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from grasp_models.liegrasp.lie import se3_exp, se3_log, so3_exp, so3_log
from grasp_models.liegrasp.train import gaussian_quality, train

FIXTURE = Path(__file__).with_name("data") / "diffusion_scene.npz"
TINY = {"num_object_points": 256, "num_table_points": 64, "sa1_centroids": 64, "num_grasp_points": 64,
        "sa1_dims": [16, 32], "sa2_dims": [48, 48], "head_hidden": 48}

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def test_se3_exp_log_round_trip_on_random_poses():
    rng = np.random.default_rng(0)
    # random rotations (uniform), including tiny and near-π angles, and random translations
    rots = Rotation.random(400, random_state=1)
    w = rots.as_rotvec()
    w[:20] *= 1e-7
    w[20:40] = w[20:40] / np.linalg.norm(w[20:40], axis=1, keepdims=True) * (np.pi - 1e-6)
    R = torch.from_numpy(Rotation.from_rotvec(w).as_matrix())
    t = torch.from_numpy(rng.normal(0, 0.2, (400, 3)))
    xi = se3_log(R, t)
    R2, t2 = se3_exp(xi)
    torch.testing.assert_close(R2, R, atol=1e-9, rtol=0)
    torch.testing.assert_close(t2, t, atol=1e-9, rtol=0)
    torch.testing.assert_close(xi[:, 3:], torch.from_numpy(w), atol=1e-9, rtol=0)  # angles < π: the log is unique
    # and the other way round, against scipy's rotation vectors
    v = torch.from_numpy(rng.normal(0, 1, (200, 6)))
    v[:, 3:] *= 0.9
    torch.testing.assert_close(so3_exp(v[:, 3:]), torch.from_numpy(Rotation.from_rotvec(v[:, 3:].numpy()).as_matrix()))
    torch.testing.assert_close(se3_log(*se3_exp(v)), v, atol=1e-9, rtol=0)
    torch.testing.assert_close(so3_log(so3_exp(v[:, 3:])), v[:, 3:], atol=1e-9, rtol=0)


def test_gaussian_quality_target_is_one_at_a_ground_truth_point_and_falls_with_distance():
    d = torch.tensor([0.0, 0.002, 0.005, 0.01, 0.02, 0.05])
    q = gaussian_quality(d, 0.01)
    assert q[0] == 1.0 and torch.all(q[1:] < q[:-1]) and q[-1] < 1e-5
    assert abs(float(q[3]) - float(np.exp(-0.5))) < 1e-6  # one sigma


@pytest.fixture(scope="module")
def tiny_model(tmp_path_factory):
    with np.load(FIXTURE) as z:
        scene = {k: z[k] for k in z.files}
    out = tmp_path_factory.mktemp("lg") / "tiny.pt"
    meta = train([scene], out, minutes=None, steps=60, batch_size=2, val_scenes=0, threads=1, config=TINY,
                 progress=False, log_every=1)
    return out, meta


def test_tiny_training_losses_fall(tiny_model):
    _, meta = tiny_model
    h = meta["history"]
    assert len(h) == 60 and all(np.isfinite(r["total"]) for r in h)
    for key in ("total", "pose", "quality"):
        first, last = np.mean([r[key] for r in h[:10]]), np.mean([r[key] for r in h[-10:]])
        assert last < 0.8 * first, (key, first, last)


def test_proposer_valid_and_deterministic(tiny_model, small_env):
    from grasp_models.constraints import GraspConstraints
    from grasp_models.liegrasp.proposer import LieGraspProposer

    path, _ = tiny_model
    prop = LieGraspProposer(path, num_grasps=16)
    obs, _ = small_env.reset(seed=2)
    v = obs["valid"] > 0
    pts, seg, rgb = obs["points"][v], obs["segmentation"][v], obs["rgb"][v]
    a, b, c = (prop.propose(pts, segmentation=seg, rng=np.random.default_rng(s), colors=rgb) for s in (1, 1, 2))
    assert 0 < len(a) <= 16
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.scores, b.scores)
    assert len(a) != len(c) or not np.allclose(a.positions, c.positions)
    assert np.all(np.diff(a.scores) <= 0) and np.all((a.scores >= 0) & (a.scores <= 1))
    # every returned grasp passed the constraints after its approach refinement
    C = GraspConstraints()
    assert C.check(C.cloud(pts), a.positions, a.rotations, a.widths).passed.all()


def test_corrupt_or_foreign_checkpoints_give_clear_errors(tiny_model, tmp_path):
    from grasp_models.liegrasp.checkpoint import load_liegrasp

    path, _ = tiny_model
    model, meta = load_liegrasp(path)
    assert meta["steps"] == 60 and model.config["num_grasp_points"] == 64
    bad = tmp_path / "bad.pt"
    bad.write_bytes(path.read_bytes()[:2000])
    with pytest.raises(RuntimeError, match="corrupt"):
        load_liegrasp(bad)
    with pytest.raises(FileNotFoundError, match="train_liegrasp"):
        load_liegrasp(tmp_path / "missing.pt")
    payload = torch.load(path, weights_only=True)
    payload["format"] = "something-else"
    torch.save(payload, bad)
    with pytest.raises(ValueError, match="not a LieGrasPFormer checkpoint"):
        load_liegrasp(bad)


def test_shipped_checkpoints_are_small_load_and_propose(small_env):
    from grasp_models.liegrasp.checkpoint import DEFAULT_CHECKPOINT, POINTNET_CHECKPOINT, load_liegrasp
    from grasp_models.registry import make_proposer

    for path, attention in ((DEFAULT_CHECKPOINT, True), (POINTNET_CHECKPOINT, False)):
        assert path.stat().st_size < 20e6
        model, meta = load_liegrasp(path)
        assert model.config["use_transformer"] is attention
        assert meta["train_time_s"] <= 3600 and meta["train_scenes"] > 0
    obs, _ = small_env.reset(seed=5)
    v = obs["valid"] > 0
    g = make_proposer("liegrasp", num_grasps=32).propose(obs["points"][v], segmentation=obs["segmentation"][v],
                                                          rng=np.random.default_rng(0), colors=obs["rgb"][v])
    assert 0 < len(g) <= 32 and np.any(g.object_ids >= 0)
