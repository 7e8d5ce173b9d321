"""Affect latency: text per utterance (p50/p95) and batched, face per frame, voice per clip.

    python benchmarks/bench_affect.py [--threads 2] [--repeats 200] [--json]

Text affect goes through the model the app uses (`TextAffectModel.load_default()`),
one utterance at a time as the EstimateAffect leaf calls it (target: p95 <= 20 ms on
2 cores) and in batches of 32 (throughput), with 1 torch thread and with `--threads`
side by side: on a loaded machine a 2-thread team can cost more than it saves.
Face: mediapipe face mesh plus the landmark features on skimage's astronaut photo,
per frame. Voice: prosody of a 3 s espeak-ng utterance, per clip. Fusion: one
decision/feature/model-level fusion of a turn's face, body and voice frames.
Every figure is measured in this one run, side by side; the last line is a
one-line JSON summary.
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

UTTERANCES = [
    "I can't believe you did that!",
    "That's wonderful news, I'm so happy for you.",
    "Hmm, I don't really know.",
    "Why would anyone say something like that to me?",
    "Oh no, I lost my keys again.",
    "Wow, really? That's amazing!",
    "I'm scared of what might happen next.",
    "Ugh, that smell is disgusting.",
]


def timings(fn: Callable[[], object], repeats: int, warmup: int = 5) -> list[float]:
    for _ in range(warmup):
        fn()
    out = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        out.append((time.perf_counter() - start) * 1000.0)
    return out


def pct(values: list[float], q: float) -> float:
    return float(np.percentile(values, q))


def report(name: str, values: list[float]) -> dict[str, float]:
    p50, p95 = pct(values, 50), pct(values, 95)
    print(f"{name:<34} p50 {p50:8.2f} ms   p95 {p95:8.2f} ms   n={len(values)}")
    return {"p50_ms": p50, "p95_ms": p95}


def bench_text(repeats: int, threads: int) -> dict[str, dict[str, float]] | None:
    """Per thread setting (1 and `threads`): one utterance p50/p95, batches of 32."""
    try:
        from pepper_app.affect.text import TextAffectModel

        model = TextAffectModel.load_default()
    except Exception as exc:  # another team's model; report its absence, measure the rest
        print(f"text affect: skipped ({exc})")
        return None
    out = {}
    batch = (UTTERANCES * 4)[:32]
    turn = iter(range(10**9))

    def one() -> object:
        return model.predict([UTTERANCES[next(turn) % len(UTTERANCES)]])

    for n_threads in sorted({1, threads}):
        torch.set_num_threads(n_threads)
        single = timings(one, repeats)
        row = report(f"text, one utterance, {n_threads} thread(s)", single)
        batched = timings(lambda: model.predict(batch), max(10, repeats // 10), warmup=2)
        batch_ms = statistics.median(batched)
        row["batched_per_s"] = 32 / (batch_ms / 1000.0)
        print(
            f"{f'text, batches of 32, {n_threads} thread(s)':<34} "
            f"{row['batched_per_s']:8.1f} utterances/s (median batch {batch_ms:.1f} ms)"
        )
        out[f"{n_threads}t"] = row
    torch.set_num_threads(threads)
    return out


def bench_face(repeats: int) -> dict[str, float] | None:
    try:
        from skimage import data

        from pepper_app.affect.face import FaceMeshExtractor, face_features
    except ImportError as exc:
        print(f"face: skipped ({exc})")
        return None
    try:
        extractor = FaceMeshExtractor(static_image_mode=False)
    except Exception as exc:
        print(f"face: skipped ({exc}; install the [vision] extra)")
        return None
    image = data.astronaut()
    landmarks = extractor.landmarks(image)
    assert landmarks is not None
    mesh = timings(lambda: extractor.landmarks(image), repeats // 4)
    geometry = timings(lambda: face_features(landmarks), repeats)
    extractor.close()
    out = {f"mesh_{k}": v for k, v in report("face mesh (512x512), per frame", mesh).items()}
    out |= {f"features_{k}": v for k, v in report("face features from landmarks", geometry).items()}
    return out


def bench_voice(repeats: int) -> dict[str, float] | None:
    from pepper_app.affect.voice import prosody, read_wav

    espeak = shutil.which("espeak-ng")
    if espeak is None:
        print("voice: skipped (espeak-ng not installed)")
        return None
    with tempfile.TemporaryDirectory() as tmp:
        wav = Path(tmp) / "clip.wav"
        text = "I went to the market this morning and bought fresh bread."
        subprocess.run([espeak, "-w", str(wav), text], check=True, capture_output=True)
        audio, rate = read_wav(wav)
    seconds = len(audio) / rate
    clip = timings(lambda: prosody(audio, rate), max(20, repeats // 4))
    out = report(f"voice prosody, {seconds:.1f} s clip", clip)
    out["clip_s"] = seconds
    out["realtime_factor"] = seconds * 1000.0 / out["p50_ms"]
    return out


def bench_fusion(repeats: int) -> dict[str, dict[str, float]]:
    from pepper_app.affect.base import TurnObservations
    from pepper_app.affect.config import AffectConfig
    from pepper_app.affect.factory import build_estimator
    from pepper_app.core.observations import BodyObservation, FaceObservation, VoiceObservation

    obs = TurnObservations(
        text=None,
        face=tuple(FaceObservation(0.2 * k, "p", 0.1, 0.08, 0.4, 0.5, 0.27) for k in range(5)),
        body=tuple(BodyObservation(0.2 * k, "p", 0.4, 0.6, 0.2) for k in range(3)),
        voice=tuple(VoiceObservation(0.2 * k, "p", 190, 30, -18, 5, 0.2) for k in range(8)),
        user_id="p",
    )
    out = {}
    threads = torch.get_num_threads()
    # The learned nets are tiny: on a loaded machine torch's thread team costs more
    # than the arithmetic, so each is measured with 1 thread beside the setting asked for.
    for n_threads in sorted({1, threads}):
        torch.set_num_threads(n_threads)
        for kind in ("decision", "feature", "model"):
            config = AffectConfig(fusion=kind, modalities=("face", "body", "voice"))  # type: ignore[arg-type]
            estimate = build_estimator(config).estimate
            out[f"{kind}_{n_threads}t"] = report(
                f"{kind} fusion, one turn, {n_threads} thread(s)",
                timings(lambda e=estimate: e(obs), repeats),  # type: ignore[misc]
            )
    torch.set_num_threads(threads)
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument(
        "--threads", type=int, default=2, help="torch CPU threads (target: 2 cores)"
    )
    parser.add_argument("--repeats", type=int, default=200)
    parser.add_argument(
        "--json", action="store_true", help="(the JSON line is always printed last)"
    )
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    print(f"torch {torch.__version__}, {args.threads} threads, python {sys.version.split()[0]}")
    text = bench_text(args.repeats, args.threads)
    face = bench_face(args.repeats)
    voice = bench_voice(args.repeats)
    fusion = bench_fusion(args.repeats)
    summary: dict[str, object] = {
        "threads": args.threads,
        "text": text,
        "text_p95_target_ms": 20.0,
        "text_best_p95_ms": None if text is None else min(r["p95_ms"] for r in text.values()),
        "face": face,
        "voice": voice,
        "fusion": fusion,
    }
    if text is not None:
        for setting, row in text.items():
            ratio = row["p95_ms"] / 20.0
            print(
                f"text p95 with {setting}: {row['p95_ms']:.2f} ms = {ratio:.2f} x the 20 ms target"
            )
        summary["text_p95_met"] = min(r["p95_ms"] for r in text.values()) <= 20.0
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
