"""An optional relevance reader for simulated people that uses a sentence encoder.

`semantic_relate` is the cosine similarity of two lines under plain
all-MiniLM-L6-v2 (`pepper_app.policy.coherence.embed`, the encoder the robot's
text model is built on). The simulator's default relevance reader is
`sim.appraisal.lexical_relate`, which shares nothing with the robot: a person
who judged replies with the robot's own encoder would reward a policy for
agreeing with that encoder, not for making sense. This one is kept for
benchmarks that ask how replies read under MiniLM (`benchmarks/bench_ppo_sense.py`),
and is never a taste term (`sim.appraisal` does not import it).
"""

from __future__ import annotations


def semantic_relate(said: str, utterance: str) -> float:
    """Cosine similarity of two lines under plain all-MiniLM-L6-v2 (loaded once)."""
    from pepper_app.policy.coherence import embed

    rows = embed([said, utterance])
    return float(rows[0] @ rows[1])
