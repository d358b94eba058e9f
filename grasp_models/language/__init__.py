"""Instruction features shared by the language-conditioned parts: the offline MiniLM sentence encoder
(:mod:`.text_embedding`) and the grounding that carries over to unseen words — XKCD colour match and
the seen-sentence projection (:mod:`.grounding`). Used by the A²-style policy (``policies.alignment``),
the RL observation and the language-conditioned diffusion proposer (``diffusion-lang``)."""
