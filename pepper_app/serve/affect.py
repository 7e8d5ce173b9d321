"""`pepper-app serve affect`: the text emotion model and the fusion for many robots.

`pepper/affect/text` predicts the affect of utterances; `pepper/affect/fuse`
fuses one turn's per-modality readings with the server's `[affect] fusion`
(and `fusion_model`). The face, body and voice estimators stay on the robot:
they are cheap and keep per-user baselines of the frames they see, and their
readings travel already normalised. Neither op holds per-user state, so
requests run in parallel, one lock per model (torch modules are not documented
as thread-safe for concurrent forward passes).
"""

from __future__ import annotations

import threading
from typing import Any

from pepper_app.affect.factory import TextModel
from pepper_app.affect.fusion import Fusion
from pepper_app.core.affect_types import MODALITIES
from pepper_app.remote import wire
from pepper_app.serve.server import RequestError

MAX_TEXTS = 64
MAX_CONTEXT = 16


class AffectService:
    """The `text` handler over one text model."""

    def __init__(self, model: TextModel, fusion: Fusion | None = None) -> None:
        self.model = model
        self.fusion = fusion
        self._lock = threading.Lock()
        self._fusion_lock = threading.Lock()
        self.predictions = 0
        self.fusions = 0

    def handlers(self) -> dict[str, Any]:
        handlers: dict[str, Any] = {"text": self.handle_text}
        if self.fusion is not None:
            handlers["fuse"] = self.handle_fuse
        return handlers

    def handle_fuse(self, body: dict[str, Any]) -> dict[str, Any]:
        assert self.fusion is not None
        readings = wire.readings_from_wire(body.get("readings"))
        if len(readings) > len(MODALITIES):
            raise RequestError(
                f"fuse.readings: {len(readings)} modalities, at most {len(MODALITIES)}"
            )
        with self._fusion_lock:
            fused = self.fusion.fuse(readings)
            self.fusions += 1
        return {"affect": wire.affect_to_wire(fused), "fusion": self.fusion.kind}

    def handle_text(self, body: dict[str, Any]) -> dict[str, Any]:
        texts = wire.field(body, "texts", list, "text")
        if not 1 <= len(texts) <= MAX_TEXTS:
            raise RequestError(f"text.texts: {len(texts)} texts, expected 1..{MAX_TEXTS}")
        for i, text in enumerate(texts):
            if not isinstance(text, str) or not text.strip():
                raise RequestError(f"text.texts[{i}]: expected a non-empty string")
        contexts = None
        if body.get("contexts") is not None:
            raw = wire.field(body, "contexts", list, "text")
            if len(raw) != len(texts) or not all(
                isinstance(c, list) and len(c) <= MAX_CONTEXT and all(isinstance(s, str) for s in c)
                for c in raw
            ):
                raise RequestError(
                    f"text.contexts: expected {len(texts)} lists of at most {MAX_CONTEXT} strings"
                )
            contexts = raw
        with self._lock:
            affects = self.model.predict(texts, contexts)
            self.predictions += len(texts)
        return {"affects": [wire.affect_to_wire(a) for a in affects]}

    def status(self) -> dict[str, Any]:
        return {"predictions": self.predictions, "fusions": self.fusions}
