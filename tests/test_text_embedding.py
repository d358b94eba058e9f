"""The hashed instruction embedding: deterministic, unit length, subwords shared by related words."""

import subprocess
import sys

import numpy as np
import pytest

from graspenvs.text_embedding import EMBEDDING_DIM, embed_instruction, instruction_tokens


def test_deterministic_across_processes_and_unit_length():
    e = embed_instruction("give me the red mug")
    assert e.shape == (EMBEDDING_DIM,) and e.dtype == np.float32
    assert np.isclose(np.linalg.norm(e), 1.0)
    code = "from graspenvs.text_embedding import embed_instruction as f; print(f('give me the red mug').tolist())"
    other = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert np.allclose(eval(other), e)  # no salted hash: the same vector in every process


def test_related_words_are_closer_than_unrelated_ones():
    mug = embed_instruction("give me the mug")
    assert mug @ embed_instruction("give me the mugs") > mug @ embed_instruction("give me the ball")
    assert embed_instruction("GIVE me the Mug!") @ mug == pytest.approx(1.0)
    assert instruction_tokens("a mug")[:2] == ["w:a", "c:<a>"]


def test_empty_text_and_bad_dim():
    assert not embed_instruction("  ").any()
    with pytest.raises(ValueError):
        embed_instruction("x", dim=0)
