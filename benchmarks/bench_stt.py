"""Speech-to-text on synthetic speech: word error rate, latency, real-time factor, affect cost.

    python benchmarks/bench_stt.py [--seed 0] [--snr-db 10] [--whisper DIR] [--vosk DIR]

Sentences are held out of every text the project ships (the domain LM's text
included): tests/pepper_app/speech/held_out_sentences.txt plus `EXTRA` below,
rendered by espeak-ng (`-v en-us -s 150`) with 0.5 s of silence around each, clean
and with seeded white noise at `--snr-db` below the speech's mean power. Each is
streamed through the app's own listening path (`StreamListener`: pocketsphinx's
endpointer, then the engine) in 170 ms chunks, as the robot's frames arrive.
Conditions, side by side in one run:

- pocketsphinx, general: the en-us language model the wheel ships;
- pocketsphinx, domain: the model `pepper-app listen build-lm` builds from the
  project's text (which never saw these sentences);
- whisper: faster-whisper on the wheel's tiny.en (the default engine), or on
  `--whisper DIR`; vosk on `--vosk DIR` when given.

Per condition and noise: WER, end of speech -> transcript latency p50/p95 (the
audio the endpointer needs after the speech ends, plus the decoder's finish), the
finish alone (p95), decoding real-time factor (wall time of feeding and
finishing / audio time), and the affect cost of recognition errors: the text
model's valence on the transcript against on the true sentence (mean absolute
difference) and how often its emotion agrees. Synthetic speech is not a person in
a noisy room: these figures bound what the pipeline does, not what a user will
see. Last line: one-line JSON.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from pepper_app.session.listening import domain_texts
from pepper_app.speech import synth
from pepper_app.speech.config import ListenConfig
from pepper_app.speech.factory import build_recogniser
from pepper_app.speech.ngram_lm import build_lm
from pepper_app.speech.stream import Final, StreamListener
from pepper_app.speech.types import Recogniser
from pepper_app.speech.wer import normalise, word_error_rate

HELD_OUT = Path(__file__).parents[1] / "tests/pepper_app/speech/held_out_sentences.txt"
EXTRA = (
    "My sister called me from the airport this afternoon.",
    "Do you know a good place to get coffee around here?",
    "I left my umbrella on the bus again.",
    "The kids built a snowman in the garden yesterday.",
    "We are thinking about painting the kitchen yellow.",
    "He fixed the broken chair with some glue and tape.",
    "It took me an hour to find a parking space.",
    "Our neighbours have a very noisy dog.",
    "Can you remind me to call the dentist tomorrow?",
    "She reads the newspaper every morning with her tea.",
)
VOICE = synth.Voice("en-us", rate_wpm=150, pitch=50)

CHUNK = 5440  # 170 ms of 16 kHz int16, the robot's buffer
PAD = bytes(16000)  # 0.5 s of silence


def _percentile(values: list[float], q: float) -> float | None:
    return float(np.percentile(values, q)) if values else None


def run_condition(
    recogniser: Recogniser, listen: ListenConfig, clips: list[bytes]
) -> dict[str, Any]:
    listener = StreamListener(recogniser, listen)
    hypotheses: list[str] = []
    latencies: list[float] = []
    decodes: list[float] = []
    busy = 0.0
    audio = 0.0
    for pcm in clips:
        listener.reset()
        finals: list[Final] = []
        began = time.perf_counter()
        for offset in range(0, len(pcm), CHUNK):
            finals += [
                e for e in listener.feed(pcm[offset : offset + CHUNK]) if isinstance(e, Final)
            ]
        finals += [e for e in listener.flush() if isinstance(e, Final)]
        busy += time.perf_counter() - began
        audio += len(pcm) / 32000
        hypotheses.append(" ".join(f.transcript.text for f in finals))
        latencies += [f.endpoint_delay_s + f.decode_s for f in finals]
        decodes += [f.decode_s for f in finals]
    return {"hyps": hypotheses, "latencies": latencies, "decodes": decodes, "rtf": busy / audio}


def _noisy(clip: bytes, speech: bytes, snr_db: float, rng: np.random.Generator) -> bytes:
    """`clip` plus white noise `snr_db` below the mean power of `speech` (the unpadded sentence)."""
    power = float(np.mean(np.frombuffer(speech, "<i2").astype(np.float64) ** 2))
    sigma = (power / 10 ** (snr_db / 10)) ** 0.5
    noisy = np.frombuffer(clip, "<i2") + rng.normal(0.0, sigma, len(clip) // 2)
    return np.clip(np.rint(noisy), -32768, 32767).astype("<i2").tobytes()


def affect_cost(truths: list[str], hyps: list[str], model: Any) -> tuple[float, float]:
    """(mean |valence(transcript) - valence(truth)|, emotion agreement)."""
    _, true_va = model.predict_arrays(truths)
    true_probs, _ = model.predict_arrays(truths)
    heard = [h for h in hyps if normalise(h)]
    probs = np.zeros_like(true_probs)
    va = np.zeros_like(true_va)
    if heard:
        p, v = model.predict_arrays(heard)
        rows = [i for i, h in enumerate(hyps) if normalise(h)]
        probs[rows], va[rows] = p, v
    empty = [i for i, h in enumerate(hyps) if not normalise(h)]
    probs[empty, 0] = 1.0  # nothing heard reads as neutral
    mae = float(np.mean(np.abs(va[:, 0] - true_va[:, 0])))
    agree = float(np.mean(np.argmax(probs, axis=1) == np.argmax(true_probs, axis=1)))
    return mae, agree


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0, help="the noise's seed")
    parser.add_argument("--snr-db", type=float, default=10.0, help="the noisy row's SNR")
    parser.add_argument(
        "--whisper", type=Path, metavar="DIR", help="Whisper directory (default: tiny.en)"
    )
    parser.add_argument("--vosk", type=Path, metavar="DIR", help="local Vosk model")
    args = parser.parse_args()
    if not synth.available():
        sys.stderr.write("bench_stt: espeak-ng is not installed (apt-get install espeak-ng)\n")
        return 3

    import torch

    torch.set_num_threads(1)
    lines = HELD_OUT.read_text(encoding="utf-8").splitlines()
    chosen = [line.strip() for line in lines if line.strip()] + list(EXTRA)
    t0 = time.perf_counter()
    speech = [synth.render(s, VOICE) for s in chosen]
    rng = np.random.default_rng(args.seed)
    noises = {"clean": [PAD + pcm + PAD for pcm in speech]}
    noises[f"{args.snr_db:g} dB"] = [
        _noisy(PAD + pcm + PAD, pcm, args.snr_db, rng) for pcm in speech
    ]
    print(f"rendered {len(chosen)} held-out sentences in {time.perf_counter() - t0:.1f} s")

    listen = ListenConfig()
    with tempfile.TemporaryDirectory() as tmp:
        domain_dir = Path(tmp) / "domain"
        texts = domain_texts()
        assert not set(chosen) & set(texts), "a benchmark sentence is in the domain text"
        build_lm(texts, domain_dir)
        ps = replace(listen, engine="pocketsphinx")
        conditions: list[tuple[str, Recogniser | None]] = [
            ("pocketsphinx general", build_recogniser(replace(ps, domain_lm=False))),
            (
                "pocketsphinx domain",
                build_recogniser(replace(ps, lm_dir=domain_dir, domain_lm=True)),
            ),
            ("whisper", build_recogniser(replace(listen, engine="whisper", model=args.whisper))),
        ]
        if args.vosk is not None:
            conditions.append(
                ("vosk", build_recogniser(replace(listen, engine="vosk", model=args.vosk)))
            )
        from pepper_app.affect.text import TextAffectModel

        model = TextAffectModel.load_default()
        results: dict[str, dict[str, Any]] = {}
        print(
            f"{'condition':30} {'WER':>6} {'lat p50':>8} {'lat p95':>8} {'RTF':>6} "
            f"{'finish95':>8} {'dV MAE':>7} {'emo agree':>9}"
        )
        for base, recogniser in conditions:
            assert recogniser is not None
            for noise, clips in noises.items():
                name = f"{base} {noise}"
                out = run_condition(recogniser, listen, clips)
                wer = word_error_rate(list(zip(chosen, out["hyps"], strict=True)))
                mae, agree = affect_cost(chosen, out["hyps"], model)
                p50, p95 = _percentile(out["latencies"], 50), _percentile(out["latencies"], 95)
                finish95 = _percentile(out["decodes"], 95)
                results[name] = {
                    "wer": round(wer, 4),
                    "latency_p50_ms": None if p50 is None else round(1000 * p50, 1),
                    "latency_p95_ms": None if p95 is None else round(1000 * p95, 1),
                    "finish_p95_ms": None if finish95 is None else round(1000 * finish95, 1),
                    "rtf": round(out["rtf"], 4),
                    "valence_mae": round(mae, 4),
                    "emotion_agreement": round(agree, 4),
                }
                r = results[name]
                print(
                    f"{name:30} {wer:6.3f} {r['latency_p50_ms']!s:>8} "
                    f"{r['latency_p95_ms']!s:>8} {out['rtf']:6.3f} {r['finish_p95_ms']!s:>8} "
                    f"{mae:7.3f} {agree:9.3f}",
                    flush=True,
                )
    longest = max(len(pcm) for pcm in speech) / 32000
    summary = {
        "sentences": len(chosen),
        "longest_s": round(longest, 2),
        "seed": args.seed,
        "snr_db": args.snr_db,
        "voice": f"{VOICE.name} -s {VOICE.rate_wpm}",
        "endpointer_window_s": listen.vad_window_s,
        "default_engine": listen.engine,
        "conditions": results,
    }
    print(json.dumps(summary, sort_keys=True))
    return 0


if __name__ == "__main__":
    sys.exit(main())
