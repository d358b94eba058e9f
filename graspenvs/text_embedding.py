"""A fixed-size, weight-free embedding of an instruction: hashed words and character n-grams.

``embed_instruction("give me the red mug")`` → (:data:`EMBEDDING_DIM`,) float32, unit length.
Each lower-cased word and each character 3-gram of ``"<word>"`` (fastText-style subwords) adds 1 to
the bucket ``crc32(token) % dim`` (word and subword tokens are prefixed differently, so they hash
apart); the vector is then L2-normalised. It is deterministic across processes and machines (no
Python ``hash`` salt) and costs ~20 µs per call.

Why this and not a pretrained sentence encoder: the encoders we could use here ship their weights
through a model hub, not inside a PyPI package, and nothing may be downloaded at run time. The
learned part lives in the policy (a linear layer over these buckets = a learned embedding of the
template vocabulary and its subwords). Subwords give some transfer to unseen wording that shares
letters with seen words ("mug" / "mugs", "marker" / "markers"); a word with no shared subword
(an unseen object name) reaches the policy only through the template words around it.
"""

from __future__ import annotations

import re
import zlib

import numpy as np

EMBEDDING_DIM = 256
NGRAM = 3
_WORD = re.compile(r"[a-z0-9]+")


def instruction_tokens(text: str) -> list[str]:
    """The hashed tokens of ``text``: ``w:<word>`` for each word, ``c:<3-gram>`` for its subwords."""
    tokens: list[str] = []
    for word in _WORD.findall(text.lower()):
        tokens.append("w:" + word)
        padded = f"<{word}>"
        tokens.extend("c:" + padded[i:i + NGRAM] for i in range(len(padded) - NGRAM + 1))
    return tokens


def embed_instruction(text: str, dim: int = EMBEDDING_DIM) -> np.ndarray:
    """Unit-length (dim,) float32 bag of hashed tokens (all zeros for text without words)."""
    if dim < 1:
        raise ValueError(f"dim must be >= 1, got {dim}")
    out = np.zeros(dim, dtype=np.float32)
    for tok in instruction_tokens(text):
        out[zlib.crc32(tok.encode()) % dim] += 1.0
    norm = float(np.linalg.norm(out))
    return out / norm if norm > 0 else out
