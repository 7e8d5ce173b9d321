"""Fusing the per-modality readings of a turn into one `Affect`.

Three strategies, chosen by `AffectConfig.fusion`:

- decision (default): a confidence-weighted average of the modalities'
  estimates, each weighted per dimension by how much that modality can tell
  (a voice says much about arousal and little about valence or which emotion).
  Where a per-modality calibrator is shipped (`decision.safetensors`), each
  modality's estimate is first recalibrated from its own features and estimate
  (a small MLP per modality, trained on simulator data): late fusion of
  per-modality decisions, each made as well as that modality alone can;
- feature: the modalities' feature vectors concatenated, with a presence mask,
  into a small MLP;
- model: a small transformer encoder over one token per present modality (its
  projected features plus a learned modality embedding) and a summary token,
  missing modalities masked out of attention.

The learned two read `modality_input` vectors: a modality's normalised features
followed by its own estimate (probabilities, valence, arousal, confidence), so
they start from what each modality already knows. Their weights are trained on
simulator data by `pepper_app.training.fusion_train` and ship in
`pepper_app/affect/models/fusion/`.

A reading that is not a proper estimate (NaN or negative probabilities, values
out of range) is ignored with a warning; with nothing left the result is a
zero-confidence neutral, never NaN.
"""

from __future__ import annotations

import json
import logging
import math
from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file
from torch import nn

from pepper_app.affect.modality import AFFECT_DIM, ModalityReading, affect_vector, make_affect
from pepper_app.core.affect_types import EMOTIONS, MODALITIES, Affect
from pepper_app.core.atomic import atomic_path, write_text
from pepper_app.core.errors import DataError

log = logging.getLogger(__name__)

DEFAULT_MODEL_DIR = Path(__file__).parent / "models" / "fusion"

FEATURE_DIMS: dict[str, int] = {"text": 0, "face": 10, "body": 6, "voice": 8, "pepper": 0}
"""Length of each modality's `ModalityReading.features` (face.py, body.py, voice.py)."""

TRUST: dict[str, tuple[float, float, float]] = {
    "text": (1.0, 1.0, 0.6),
    "face": (1.0, 1.0, 0.8),
    "body": (0.2, 0.2, 0.6),
    "voice": (0.2, 0.05, 1.0),
    "pepper": (0.8, 0.8, 0.6),
}
"""Decision-level weight of each modality for (emotion probabilities, valence, arousal),
used where no trust fitted on data (`decision.json`, see fusion_train) is shipped."""


def input_dim(modality: str) -> int:
    """The width of a modality's fusion input: its features plus its affect estimate."""
    return FEATURE_DIMS[modality] + AFFECT_DIM


def usable(modality: str, reading: ModalityReading) -> bool:
    """Whether a reading is a proper estimate; logs a warning when it is not."""
    a = reading.affect
    probs = np.asarray(a.probs, dtype=np.float64)
    problem = None
    if not np.all(np.isfinite(probs)) or np.any(probs < 0) or probs.sum() <= 0:
        problem = f"probabilities {a.probs!r} are not finite non-negative numbers"
    elif not (-1.0 <= a.valence <= 1.0 and -1.0 <= a.arousal <= 1.0):
        problem = f"valence/arousal ({a.valence}, {a.arousal}) outside [-1, 1]"
    elif not 0.0 <= a.confidence <= 1.0:
        problem = f"confidence {a.confidence} outside [0, 1]"
    elif reading.features.shape != (FEATURE_DIMS.get(modality, -1),):
        problem = (
            f"features of shape {reading.features.shape}, expected ({FEATURE_DIMS.get(modality)},)"
        )
    elif not np.all(np.isfinite(reading.features)):
        problem = "features are not finite"
    if problem is not None:
        log.warning("%s reading ignored: %s", modality, problem)
        return False
    return True


def combined_confidence(readings: Mapping[str, ModalityReading]) -> float:
    """1 - prod(1 - c): independent evidence adds up, never beyond 1."""
    miss = 1.0
    for reading in readings.values():
        miss *= 1.0 - reading.affect.confidence
    return 1.0 - miss


class Fusion(ABC):
    """Turns one turn's per-modality readings into the fused estimate."""

    kind: str

    def fuse(self, readings: Mapping[str, ModalityReading]) -> Affect:
        """Fuse the usable readings; a zero-confidence neutral when none is usable."""
        good = {m: r for m, r in readings.items() if m in MODALITIES and usable(m, r)}
        for m in readings.keys() - set(MODALITIES):
            log.warning(
                "reading of unknown modality %r ignored (known: %s)", m, ", ".join(MODALITIES)
            )
        if not good:
            return Affect.neutral("fused", confidence=0.0)
        return self._fuse(good)

    @abstractmethod
    def _fuse(self, readings: Mapping[str, ModalityReading]) -> Affect: ...


class DecisionFusion(Fusion):
    """Confidence-weighted average of the modalities' (calibrated) estimates, per dimension."""

    kind = "decision"

    def __init__(
        self,
        trust: Mapping[str, tuple[float, float, float]] | None = None,
        calibration: Mapping[str, FeatureFusionNet] | None = None,
    ) -> None:
        self.trust = dict(TRUST if trust is None else trust)
        self.calibration = {m: net.eval() for m, net in (calibration or {}).items()}

    @classmethod
    def load(cls, directory: Path) -> DecisionFusion:
        """Load the decision fusion fitted into `directory`, or the built-in one.

        Trust is read from `decision.json` when `directory` has it, else `TRUST`;
        the per-modality calibrators from `decision.safetensors` when it has them.

        Raises:
            DataError: a file is present but cannot be read.
        """
        path = directory / "decision.json"
        if not path.is_file():
            return cls()
        try:
            body = json.loads(path.read_text(encoding="utf-8"))
            trust = {m: (float(w[0]), float(w[1]), float(w[2])) for m, w in body["trust"].items()}
            calibrated = [m for m in body.get("calibrated", []) if m in MODALITIES]
            hyper = dict(body.get("calibration_hyper", {}))
        except (OSError, ValueError, KeyError, TypeError, IndexError, RecursionError) as exc:
            # ValueError: also bytes that are not UTF-8; RecursionError: JSON nested too deep.
            raise DataError(f"{path}: cannot read the decision-level trust ({exc})") from exc
        calibration: dict[str, FeatureFusionNet] = {}
        if calibrated:
            weights = directory / "decision.safetensors"
            try:
                tensors = load_file(str(weights))
                for m in calibrated:
                    net = FeatureFusionNet((m,), **hyper)
                    prefix = f"{m}."
                    net.load_state_dict(
                        {k[len(prefix) :]: v for k, v in tensors.items() if k.startswith(prefix)}
                    )
                    calibration[m] = net
            except (OSError, ValueError, TypeError, RuntimeError, SafetensorError) as exc:
                raise DataError(
                    f"{weights}: cannot load the decision-level calibrators ({exc})"
                ) from exc
        return cls(TRUST | trust, calibration)

    def save(self, directory: Path, info: Mapping[str, Any] | None = None) -> None:
        directory.mkdir(parents=True, exist_ok=True)
        body: dict[str, Any] = {"trust": {m: list(w) for m, w in self.trust.items()}}
        if self.calibration:
            body["calibrated"] = sorted(self.calibration)
            body["calibration_hyper"] = {"hidden": next(iter(self.calibration.values())).hidden}
            tensors = {
                f"{m}.{k}": v.detach().contiguous()
                for m, net in self.calibration.items()
                for k, v in net.state_dict().items()
            }
            with atomic_path(directory / "decision.safetensors") as tmp:
                save_file(tensors, str(tmp))
        write_text(
            directory / "decision.json", json.dumps({**body, **(info or {})}, indent=2) + "\n"
        )

    def calibrated(self, modality: str, reading: ModalityReading) -> ModalityReading:
        """The reading with its estimate recalibrated (unchanged without a calibrator).

        The modality's own confidence is kept, since it says how well it saw the person.
        """
        net = self.calibration.get(modality)
        if net is None:
            return reading
        inputs, mask = encode([{modality: reading}], (modality,))
        with torch.inference_mode():
            logits, va = net(inputs, mask)
        probs = torch.softmax(logits[0], dim=0).numpy()
        valence, arousal = (float(x) for x in va[0])
        affect = make_affect(probs, valence, arousal, reading.affect.confidence, modality)
        return ModalityReading(affect, reading.features, reading.extras)

    def _fuse(self, readings: Mapping[str, ModalityReading]) -> Affect:
        probs = np.zeros(len(EMOTIONS))
        sums = np.zeros(3)
        valence = arousal = 0.0
        calibrated = {m: self.calibrated(m, r) for m, r in readings.items()}
        for modality, reading in calibrated.items():
            a = reading.affect
            wp, wv, wa = (a.confidence * w for w in self.trust.get(modality, (1.0, 1.0, 1.0)))
            probs += wp * np.asarray(a.probs)
            valence += wv * a.valence
            arousal += wa * a.arousal
            sums += (wp, wv, wa)
        if sums[0] <= 0:
            probs = np.mean([r.affect.probs for r in calibrated.values()], axis=0)
        return make_affect(
            probs,
            valence / sums[1] if sums[1] > 0 else 0.0,
            arousal / sums[2] if sums[2] > 0 else 0.0,
            combined_confidence(readings),
            "fused",
        )


def modality_input(modality: str, reading: ModalityReading) -> np.ndarray:
    """What a learned fusion reads of one modality: features, then its own estimate."""
    return np.concatenate([reading.features, affect_vector(reading.affect)]).astype(np.float32)


def encode(
    readings: Sequence[Mapping[str, ModalityReading]], modalities: Sequence[str]
) -> tuple[dict[str, torch.Tensor], torch.Tensor]:
    """Batch readings into per-modality inputs (zeros where absent) and a presence mask."""
    inputs = {m: np.zeros((len(readings), input_dim(m)), dtype=np.float32) for m in modalities}
    mask = np.zeros((len(readings), len(modalities)), dtype=np.float32)
    for i, turn in enumerate(readings):
        for j, m in enumerate(modalities):
            if m in turn:
                inputs[m][i] = modality_input(m, turn[m])
                mask[i, j] = 1.0
    return {m: torch.from_numpy(x) for m, x in inputs.items()}, torch.from_numpy(mask)


class _Heads(nn.Module):
    def __init__(self, width: int) -> None:
        super().__init__()
        self.emotion = nn.Linear(width, len(EMOTIONS))
        self.va = nn.Linear(width, 2)

    def forward(self, h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.emotion(h), torch.tanh(self.va(h))


class FeatureFusionNet(nn.Module):
    """Feature-level fusion: masked concatenation of the modality inputs -> MLP."""

    def __init__(self, modalities: Sequence[str], hidden: int = 64, dropout: float = 0.1) -> None:
        super().__init__()
        self.modalities = tuple(modalities)
        self.hidden = hidden
        width = sum(input_dim(m) for m in self.modalities) + len(self.modalities)
        self.body = nn.Sequential(
            nn.Linear(width, hidden),
            nn.GELU(),
            nn.Dropout(dropout),
            nn.Linear(hidden, hidden),
            nn.GELU(),
        )
        self.heads = _Heads(hidden)

    def forward(
        self, inputs: Mapping[str, torch.Tensor], mask: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        parts = [inputs[m] * mask[:, j : j + 1] for j, m in enumerate(self.modalities)]
        joined = torch.cat([*parts, mask], dim=1)
        result: tuple[torch.Tensor, torch.Tensor] = self.heads(self.body(joined))
        return result


class ModelFusionNet(nn.Module):
    """Model-level fusion: a transformer encoder over modality tokens and a summary token."""

    def __init__(
        self,
        modalities: Sequence[str],
        width: int = 32,
        heads: int = 4,
        layers: int = 2,
        dropout: float = 0.1,
    ) -> None:
        super().__init__()
        self.modalities = tuple(modalities)
        self.project = nn.ModuleDict({m: nn.Linear(input_dim(m), width) for m in self.modalities})
        self.modality_embedding = nn.Parameter(torch.randn(len(self.modalities), width) * 0.02)
        self.summary = nn.Parameter(torch.zeros(1, 1, width))
        layer = nn.TransformerEncoderLayer(
            width, heads, dim_feedforward=2 * width, dropout=dropout, batch_first=True
        )
        self.encoder = nn.TransformerEncoder(layer, layers, enable_nested_tensor=False)
        self.norm = nn.LayerNorm(width)
        self.heads = _Heads(width)

    def forward(
        self, inputs: Mapping[str, torch.Tensor], mask: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        tokens = torch.stack([self.project[m](inputs[m]) for m in self.modalities], dim=1)
        tokens = tokens + self.modality_embedding
        summary = self.summary.expand(tokens.shape[0], -1, -1)
        sequence = torch.cat([summary, tokens], dim=1)
        present = torch.cat([torch.ones_like(mask[:, :1]), mask], dim=1)
        hidden = self.encoder(sequence, src_key_padding_mask=present < 0.5)
        result: tuple[torch.Tensor, torch.Tensor] = self.heads(self.norm(hidden[:, 0]))
        return result


NETS: dict[str, type[nn.Module]] = {"feature": FeatureFusionNet, "model": ModelFusionNet}


class LearnedFusion(Fusion):
    """Feature- or model-level fusion with trained weights."""

    def __init__(self, kind: str, net: nn.Module, info: Mapping[str, Any] | None = None) -> None:
        if kind not in NETS:
            raise ValueError(f"learned fusion kind {kind!r}: expected one of {', '.join(NETS)}")
        self.kind = kind
        self.net = net.eval()
        self.modalities: tuple[str, ...] = tuple(net.modalities)  # type: ignore[arg-type]
        self.info = dict(info or {})

    @classmethod
    def create(cls, kind: str, modalities: Sequence[str], **hyper: Any) -> LearnedFusion:
        net = NETS[kind](modalities, **hyper)
        return cls(kind, net, {"kind": kind, "modalities": list(modalities), "hyper": hyper})

    def _fuse(self, readings: Mapping[str, ModalityReading]) -> Affect:
        known = {m: r for m, r in readings.items() if m in self.modalities}
        if not known:
            log.warning(
                "%s fusion was trained on %s, none present: using decision fusion",
                self.kind,
                ", ".join(self.modalities),
            )
            return DecisionFusion().fuse(readings)
        inputs, mask = encode([known], self.modalities)
        with torch.inference_mode():
            logits, va = self.net(inputs, mask)
        probs = torch.softmax(logits[0], dim=0).numpy()
        valence, arousal = (float(x) for x in va[0])
        if not (np.all(np.isfinite(probs)) and math.isfinite(valence) and math.isfinite(arousal)):
            log.warning(
                "%s fusion produced non-finite output: falling back to decision fusion", self.kind
            )
            return DecisionFusion().fuse(readings)
        return make_affect(probs, valence, arousal, combined_confidence(known), "fused")

    def save(self, directory: Path) -> None:
        directory.mkdir(parents=True, exist_ok=True)
        tensors = {k: v.detach().contiguous() for k, v in self.net.state_dict().items()}
        with atomic_path(directory / f"{self.kind}.safetensors") as tmp:
            save_file(tensors, str(tmp))
        write_text(directory / f"{self.kind}.json", json.dumps(self.info, indent=2) + "\n")

    @classmethod
    def load(cls, directory: Path, kind: str) -> LearnedFusion:
        """Load `<kind>.safetensors` + `<kind>.json` from `directory` (DataError if unusable)."""
        weights = directory / f"{kind}.safetensors"
        meta = directory / f"{kind}.json"
        if not weights.is_file() or not meta.is_file():
            raise DataError(
                f"{directory}: no trained {kind}-level fusion ({weights.name} + {meta.name}); "
                "train one with `python -m pepper_app.training.fusion_train`"
            )
        try:
            info = json.loads(meta.read_text(encoding="utf-8"))
            modalities = [m for m in info["modalities"] if m in MODALITIES]
            net = NETS[kind](modalities, **info.get("hyper", {}))
            net.load_state_dict(load_file(str(weights)))
        except (OSError, ValueError, KeyError, TypeError, RuntimeError, SafetensorError) as exc:
            raise DataError(f"{weights}: cannot load the {kind}-level fusion ({exc})") from exc
        return cls(kind, net, info)


def build_fusion(kind: str, model_dir: Path | None = None) -> Fusion:
    """The fusion `AffectConfig.fusion` names; learned ones load from `model_dir`."""
    if kind == "decision":
        return DecisionFusion.load(model_dir or DEFAULT_MODEL_DIR)
    return LearnedFusion.load(model_dir or DEFAULT_MODEL_DIR, kind)
