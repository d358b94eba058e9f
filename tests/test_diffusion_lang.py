"""The language-conditioned diffusion grasp model (LGrasp6D-style): training data, widening, guidance, proposer."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from grasp_models.diffusion.dataset import make_samples
from grasp_models.diffusion.model import DiffusionGraspModel
from grasp_models.diffusion.train import init_from, load_config, train
from graspenvs.objects import load_catalogue
from tests.test_diffusion import TINY, _fixture_scene

pytestmark = pytest.mark.usefixtures("one_torch_thread")
TEXT = {"dim": 16, "negative_weight": 0.15}


def _scene_with_ids() -> dict[str, np.ndarray]:
    """The diffusion fixture scene with catalogue ids for its segmentation indices (seen objects, in
    catalogue order — the fixture predates ``object_ids``; which object is which does not matter here)."""
    scene = _fixture_scene()
    seen = [o.id for o in load_catalogue() if o.split == "seen"]
    n = int(scene["segmentation"].max()) + 1
    scene["object_ids"] = np.array(seen[:n])
    return scene


@pytest.fixture(scope="module")
def lang_samples():
    cfg = load_config(**TINY, text=TEXT)
    return cfg, make_samples([_scene_with_ids()], cfg, per_scene=6, seed=0)


def test_samples_carry_a_seen_instruction_and_target_specific_labels(lang_samples):
    from tests.test_language_grounding import UNSEEN_ONLY, _words

    _, samples = lang_samples
    assert len(samples) == 6
    for s in samples:
        assert s.text["embedding"].shape == (384,) and s.text["match"].shape == (len(s.x), 2)
        assert s.text["negative"].shape == (384,)
        assert not _words([s.text["instruction"]]) & UNSEEN_ONLY, s.text["instruction"]
    # the target label: 1 on the instructed objects' points, 0 on the other objects', -1 on the table;
    # 6 draws give more than one instruction and more than one labelling
    for s in samples:
        lab = s.text["target"]
        assert set(np.unique(lab)) <= {-1.0, 0.0, 1.0} and (lab == 1).any() and (lab == 0).any()
        np.testing.assert_array_equal(lab[s.x[:, 6] > 0.5], -1.0)
    assert len({s.text["instruction"] for s in samples}) > 1
    assert len({tuple(np.flatnonzero(s.text["target"] == 1)[:5]) for s in samples}) > 1


def test_widened_model_starts_as_the_unconditioned_one(lang_samples):
    cfg, samples = lang_samples
    torch.manual_seed(0)
    plain = DiffusionGraspModel(load_config(**TINY)).eval()
    lang = DiffusionGraspModel(cfg).eval()
    widened = init_from(lang, plain.state_dict())
    assert "point_head.0.weight" in widened and "gcd.denoiser.c_mlp.weight" in widened
    s = samples[0]
    x = torch.from_numpy(s.x)[None]
    feats = plain.frozen_features(x)
    text = {k: torch.from_numpy(s.text[k])[None] for k in ("embedding", "match", "segment")}
    noise = torch.randn(1, cfg["diffused_dim"], generator=torch.Generator().manual_seed(1))
    with torch.no_grad():
        hp, fp, _, _ = plain._global(x, feats, None, training=False, noise=noise)
        hl, fl, _, _ = lang._global(x, feats, None, training=False, noise=noise, txt=lang._text(text, x))
        torch.testing.assert_close(fl, fp)
        torch.testing.assert_close(hl, hp)
        torch.testing.assert_close(lang.graspability_logit(fl, hl), plain.graspability_logit(fp, hp))
        with pytest.raises(ValueError, match="language-conditioned"):
            lang._text(None, x)


def test_tiny_conditioned_training_learns_and_negative_guidance_changes_the_latent(lang_samples):
    cfg, samples = lang_samples
    log: list[dict] = []
    model, _ = train(samples, cfg, mae_steps=10, steps=40, batch=6, grasps=24, seed=0, log=log.append, log_every=1)
    diff = [r for r in log if r["stage"] == "diffusion"]
    assert all(np.isfinite(r["total"]) and np.isfinite(r["negative"]) for r in diff)
    assert np.mean([r["negative"] for r in diff]) > 0          # the negative prompt gets a training signal
    assert np.mean([r["target"] for r in diff[-10:]]) < np.mean([r["target"] for r in diff[:10]])
    assert np.mean([r["total"] for r in diff[-10:]]) < np.mean([r["total"] for r in diff[:10]])
    s = samples[0]
    x = torch.from_numpy(s.x)[None]
    feats = model.frozen_features(x)
    txt = model._text({k: torch.from_numpy(s.text[k])[None] for k in ("embedding", "match", "segment")}, x)
    noise = torch.randn(1, cfg["diffused_dim"], generator=torch.Generator().manual_seed(2))
    with torch.no_grad():
        h0 = model._global(x, feats, None, training=False, noise=noise, txt=txt, guidance=0.0)[0]
        h0b = model._global(x, feats, None, training=False, noise=noise, txt=txt, guidance=0.0)[0]
        h5 = model._global(x, feats, None, training=False, noise=noise, txt=txt, guidance=0.5)[0]
    torch.testing.assert_close(h0, h0b)
    assert not torch.allclose(h0, h5)


@pytest.fixture(scope="module")
def lang_proposer():
    from grasp_models.registry import make_proposer

    return make_proposer("diffusion-lang", num_grasps=32)


def test_conditioned_proposer_needs_the_instruction_and_is_deterministic(lang_proposer, small_env):
    from graspenvs.proposals import propose_for_phase

    assert lang_proposer.uses_instruction and lang_proposer.model.text_conditioned
    obs, info = small_env.reset(seed=11)
    v = obs["valid"] > 0
    with pytest.raises(ValueError, match="instruction"):
        lang_proposer.propose(obs["points"][v], segmentation=obs["segmentation"][v],
                              rng=np.random.default_rng(0), colors=obs["rgb"][v])
    a, b = (propose_for_phase(obs, info, lang_proposer, None, np.random.default_rng(3), small_env.action_space)
            for _ in range(2))
    assert 0 < len(a) <= 32
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.scores, b.scores)
    assert np.all(np.isfinite(a.positions)) and np.all((a.widths > 0) & (a.widths <= 0.08))
    assert np.all(np.diff(a.scores) <= 0) and np.all((a.scores >= 0) & (a.scores <= 1))
    # another instruction moves the proposals (the model reads the text)
    other = dict(info, instruction="give me the banana" if "banana" not in info["instruction"] else "give me the red mug")
    c = propose_for_phase(obs, other, lang_proposer, None, np.random.default_rng(3), small_env.action_space)
    assert len(c) != len(a) or not np.allclose(c.positions, a.positions)


def test_segment_pool_gives_each_point_its_objects_mean_and_max():
    from grasp_models.diffusion.model import segment_pool

    f = torch.tensor([[[1.0, -2.0], [3.0, 0.0], [5.0, 4.0], [7.0, 7.0]]])
    seg = torch.tensor([[0, 1, 0, -1]])
    out = segment_pool(f, seg)
    torch.testing.assert_close(out[0, 0], torch.tensor([3.0, 1.0, 5.0, 4.0]))   # mean, max of points 0 and 2
    torch.testing.assert_close(out[0, 2], out[0, 0])
    torch.testing.assert_close(out[0, 1], torch.tensor([3.0, 0.0, 3.0, 0.0]))
    torch.testing.assert_close(out[0, 3], torch.zeros(4))                        # no segment


def test_evaluated_composition_passes_the_instruction_and_ranks_by_target(small_env):
    from grasp_models.registry import make_proposer
    from graspenvs.proposals import propose_for_phase

    prop = make_proposer("diffusion-lang+eval", num_grasps=16)
    assert prop.uses_instruction and not prop.balance_objects
    assert not make_proposer("antipodal+eval", num_grasps=16).uses_instruction
    obs, info = small_env.reset(seed=12)
    a, b = (propose_for_phase(obs, info, prop, None, np.random.default_rng(5), small_env.action_space)
            for _ in range(2))
    assert 0 < len(a) <= 16
    np.testing.assert_array_equal(a.positions, b.positions)
    assert np.all(np.diff(a.scores) <= 0) and np.all((a.scores >= 0) & (a.scores <= 1))
    # returned score = evaluator score × the object's target probability
    target = prop.last_object_target
    assert target and all(0.0 <= p <= 1.0 for p in target.values())
    w = np.array([target.get(int(o), 0.0) for o in a.object_ids])
    assert w.min() < 0.9                         # the weighting matters on this scene
    ev = prop.evaluator.score(prop.constraints.cloud(obs["points"][obs["valid"] > 0]), a.positions, a.rotations,
                              a.widths, np.random.default_rng(0))
    np.testing.assert_allclose(a.scores, ev * w, atol=0.1)
