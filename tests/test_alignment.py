"""The A²-style alignment policy: BC data from real scenes, a short training run, the shipped checkpoint."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

from grasp_models.registry import make_place_proposer, make_proposer
from graspenvs.proposals import propose_for_phase
from policies import make_policy
from policies.alignment.checkpoint import (
    DEFAULT_CHECKPOINT,
    PLACE_CHECKPOINT,
    load_checkpoint,
    save_checkpoint,
)
from policies.alignment.data import generate_scene
from policies.alignment.model import AlignmentNet, quat_wxyz_to_axes
from policies.alignment.policy import AlignmentPolicy
from policies.alignment.train import train


@pytest.fixture(scope="module")
def bc_dir(tmp_path_factory):
    """Two pick scenes, one place scene and one pick-n-place scene (both of its decisions) of real BC
    data (seeds far from every other use)."""
    out = tmp_path_factory.mktemp("bc")
    grasp, place = make_proposer("antipodal"), make_place_proposer()
    for task, env_id, seeds, kw in (("pick", "graspenvs/ClutterPick-v0", (990001, 990002), {"num_objects": 6}),
                                    ("place", "graspenvs/ClutterPlace-v0", (990003,), {"num_objects": 6}),
                                    ("pickplace", "graspenvs/ClutterPickPlace-v0", (990004,),
                                     {"num_objects": 4, "place_objects": 4})):
        env = gym.make(env_id, camera_width=64, camera_height=64, **kw)
        for s in seeds:
            files = generate_scene(env, task, s, grasp, place, instructions=6)
            expected = {"pickplace-grasp", "pickplace-place"} if task == "pickplace" else {task}
            assert set(files) == expected
            for name, d in files.items():
                np.savez_compressed(out / f"{name}_{s:07d}.npz", **d)
        env.close()
    return out


def test_bc_labels_are_the_oracles_choices(bc_dir):
    for f in sorted(bc_dir.glob("*.npz")):
        d = np.load(f)
        assert len(d["texts"]) == len(d["positives"]) == len(d["choices"]) > 0
        for pos, c in zip(d["positives"], d["choices"]):
            assert pos.any() and pos[c]  # the oracle's pick is one of the acceptable candidates
            assert d["proposals"][c, 8] == d["proposals"][pos, 8].max()  # ... its best-scored one
        task = str(d["task"])
        if task in ("place", "pickplace-place"):
            assert np.all(d["proposals"][:, 9] == 0)  # place candidates, not grasps
        else:
            assert np.all(d["proposals"][:, 9] == 1)
        if task.startswith("pickplace"):  # each phase sees its own zone (place zone: y > 0.01 m)
            y = np.median(d["points"][d["point_mask"] > 0.5, 1])
            assert (y > 0.01) == (task == "pickplace-place")


def test_training_loss_falls(bc_dir, tmp_path):
    out = tmp_path / "a.pt"
    _, log = train(bc_dir, out, steps=40, batch_size=8, lr=3e-3, log_every=10, val_every=1000,
                   config={"num_points": 64})
    assert log[-1]["train_loss"] < 0.8 * log[0]["train_loss"]
    _, cfg, meta = load_checkpoint(out)
    assert cfg["num_points"] == 64 and meta["steps"] == 40
    # fine-tuning starts from the checkpoint's weights and config, not from random ones
    _, log2 = train(bc_dir, tmp_path / "b.pt", steps=20, batch_size=8, lr=1e-3, log_every=10, val_every=1000,
                   init=out)
    assert log2[0]["train_loss"] < 0.8 * log[0]["train_loss"]
    _, cfg2, meta2 = load_checkpoint(tmp_path / "b.pt")
    assert cfg2["num_points"] == 64 and meta2["init"] == str(out)


def test_unknown_shape_grounding_mode_is_refused():
    with pytest.raises(ValueError, match="shape_grounding: expected"):
        AlignmentPolicy(shape_grounding="yes")


def test_axes_from_quaternion_match_scipy():
    from graspenvs.grasp_set import quat_wxyz_to_matrix

    q = np.random.default_rng(0).normal(size=(5, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    approach, closing = quat_wxyz_to_axes(torch.tensor(q))
    R = quat_wxyz_to_matrix(q)
    assert np.allclose(approach.numpy(), R[:, :, 2]) and np.allclose(closing.numpy(), R[:, :, 1])


def test_masked_candidates_never_win_and_padding_changes_nothing():
    torch.manual_seed(0)
    net = AlignmentNet().eval()
    props = torch.randn(1, 6, 13)
    props[..., 9] = 1
    pts = torch.rand(1, 32, 6)
    emb = torch.rand(1, 384)
    colour = torch.rand(1, 32, 2)
    mask = torch.tensor([[1, 1, 1, 0, 0, 0]], dtype=torch.float32)
    with torch.no_grad():
        full = net(props, mask, pts, torch.ones(1, 32), emb, colour)
        alone = net(props[:, :3], mask[:, :3], pts, torch.ones(1, 32), emb, colour)
        padded = net(props, mask, torch.cat([pts, torch.zeros(1, 8, 6)], 1),
                     torch.cat([torch.ones(1, 32), torch.zeros(1, 8)], 1), emb,
                     torch.cat([colour, torch.rand(1, 8, 2)], 1))
    assert torch.isinf(full[0, 3:]).all() and torch.isfinite(full[0, :3]).all()
    assert torch.allclose(full[:, :3], alone, atol=1e-5)
    assert torch.allclose(full[:, :3], padded[:, :3], atol=1e-5)


def test_shipped_policy_acts_without_privileged_information():
    assert DEFAULT_CHECKPOINT.stat().st_size < 5e6
    env = gym.make("graspenvs/ClutterPick-v0", num_objects=6, camera_width=64, camera_height=64, privileged=False)
    try:
        obs, info = env.reset(seed=4)
        assert "segmentation" not in obs
        proposals = propose_for_phase(obs, info, make_proposer("antipodal"), None, np.random.default_rng(0),
                                      env.action_space)
        policy = make_policy("a2")
        assert policy.name == "a2" and not policy.privileged
        public = {k: v for k, v in info.items() if k != "target_indices"}
        picks = []
        for _ in range(2):
            policy.reset(seed=7)
            picks.append(policy.act(obs, proposals, public))
        assert picks[0] == picks[1] and 0 <= picks[0] < len(proposals)
        # place decisions mix the two networks' log-probabilities; grasp decisions are the first's alone
        alone, second, mixed = AlignmentPolicy(), AlignmentPolicy(PLACE_CHECKPOINT), make_policy("a2").place

        def logits(p, phase):
            p.reset(seed=3)  # the same point sample for every call
            return p.logits(obs, proposals, phase)

        a, b = logits(alone, "place"), logits(second, "place")
        mix = 0.5 * (torch.log_softmax(torch.from_numpy(a), 0) + torch.log_softmax(torch.from_numpy(b), 0)).numpy()
        assert np.allclose(logits(mixed, "place"), mix) and not np.allclose(a, b)
        assert np.array_equal(logits(mixed, "grasp"), logits(alone, "grasp"))
    finally:
        env.close()


def _same_weights(a: torch.nn.Module, b: torch.nn.Module) -> bool:
    return all(torch.equal(x, y) for x, y in zip(a.state_dict().values(), b.state_dict().values(), strict=True))


def test_a2_mixes_its_place_network_in_and_a_given_checkpoint_serves_both_phases():
    shipped, place = load_checkpoint(DEFAULT_CHECKPOINT)[0], load_checkpoint(PLACE_CHECKPOINT)[0]
    assert not _same_weights(shipped, place) and PLACE_CHECKPOINT.stat().st_size < 5e6
    policy = make_policy("a2")
    assert policy.place is policy.grasp and policy.place.name == "a2"  # one point sample for both phases
    assert _same_weights(policy.grasp.net, shipped) and _same_weights(policy.place.place_net, place)
    own = make_policy("a2", checkpoint=str(PLACE_CHECKPOINT))
    assert own.place.place_net is None and _same_weights(own.grasp.net, place)


def test_bad_checkpoints_give_clear_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="policies.alignment.train"):
        AlignmentPolicy(tmp_path / "missing.pt")
    bad = tmp_path / "corrupt.pt"
    bad.write_bytes(DEFAULT_CHECKPOINT.read_bytes()[:1000])
    with pytest.raises(RuntimeError, match="corrupt"):
        AlignmentPolicy(bad)
    other = tmp_path / "other.pt"
    torch.save({"format": "something-else"}, other)
    with pytest.raises(ValueError, match="not a policy checkpoint"):
        AlignmentPolicy(other)
    # a checkpoint trained on the earlier hashed text features is refused, naming both
    net, cfg, meta = load_checkpoint()
    old = tmp_path / "old_text.pt"
    save_checkpoint(old, net, {k: v for k, v in cfg.items() if k != "text_features"}, meta)
    with pytest.raises(ValueError, match="other text inputs.*hashed n-grams"):
        AlignmentPolicy(old)
