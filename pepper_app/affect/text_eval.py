"""A text affect model scored on MELD utterances: the classification report of its argmax."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from pepper_app.affect.meld import MeldUtterance
from pepper_app.affect.metrics import ClassificationReport


def evaluate_text_model(
    model: Any, utterances: Sequence[MeldUtterance], *, progress: bool = False, chunk: int = 256
) -> ClassificationReport:
    """Predict every utterance (with its dialogue context) and report against its label.

    Args:
        model: a `pepper_app.affect.text.TextAffectModel` (anything with its
            `config.context` and `predict_arrays`).
        utterances: MELD utterances in dialogue order.
        progress: show a progress bar over the chunks.
        chunk: utterances per prediction call.
    """
    import numpy as np
    from tqdm import tqdm

    from pepper_app.affect.meld import dialogue_contexts
    from pepper_app.affect.metrics import classification_report

    texts = [u.text for u in utterances]
    contexts = dialogue_contexts(utterances, model.config.context)
    preds: list[int] = []
    for start in tqdm(
        range(0, len(texts), chunk), desc="predicting", unit="chunk", disable=not progress
    ):
        probs, _ = model.predict_arrays(
            texts[start : start + chunk], contexts[start : start + chunk]
        )
        preds.extend(int(i) for i in np.argmax(probs, axis=1))
    return classification_report([u.label for u in utterances], preds)
