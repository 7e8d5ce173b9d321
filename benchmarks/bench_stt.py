"""Speech-to-text on synthetic speech: word error rate, latency, real-time factor, affect cost.

    python benchmarks/bench_stt.py [--seed 0] [--snr-db 10] [--voices bench,persona]
        [--engines whisper,pocketsphinx,pocketsphinx-domain] [--emulator / --no-emulator]
        [--whisper DIR] [--vosk DIR] [--beam-size N] [--early-decode-s S] [--long | --dev]

Sentences are held out of every text the project ships (the domain LM's text, the
dialogue corpus, the utterance bank, the clear lines: `test_speech` checks that
none shares a 4-gram with them): tests/pepper_app/speech/held_out_sentences.txt
and extra_held_out_sentences.txt; `--long` runs long_held_out_sentences.txt
instead (5-6 s each, the longest utterances the latency target names). `--dev`
runs the 20 sentences of dev_sentences.txt, for tuning the listening path: their
rows say "dev" and are never the figures to report. Each is rendered by espeak-ng in each voice:
"bench" (`-v en-us -s 150`) and the five persona voices the simulator speaks in
(`synth.voice_for(persona, 0)`), with 0.5 s of silence around it, clean and with
seeded white noise at `--snr-db` below the speech's mean power. Each clip is
streamed through the app's own listening path (`StreamListener`: pocketsphinx's
endpointer, then the engine) in 170 ms chunks, as the robot's frames arrive.
Engines, side by side in one run:

- pocketsphinx: the en-us language model the wheel ships;
- pocketsphinx-domain: the model `pepper-app listen build-lm` builds from the
  project's text (which never saw these sentences);
- whisper: faster-whisper on the wheel's tiny.en (the default engine), or on
  `--whisper DIR`; vosk on `--vosk DIR` when given.

The "emulator" rows go end to end: the NAOqi emulator's simulated person says
each sentence (bench voice) into its microphone over its room noise (none, then
`--snr-db`), the frames cross libqi to `NaoqiRobot`'s hearing thread, and each
sentence's text is every `Heard` that arrives before the next one starts, as
`tests/hardware/naoqi/test_hearing_noise.py` does. The emulator sends frames
three times faster than real time, so its rows carry WER only.

Per row: WER, end of speech -> transcript latency p50/p95 (with the chunks
arriving at real-time pace: `run_condition`), the decode that gave the
transcript alone (p95), early decodes and how many of them stood (in the
JSON), decoding real-time factor (wall time of feeding and finishing / audio
time), and the affect cost of recognition errors: the text model's valence
on the transcript against on the true sentence (mean absolute difference) and
how often its emotion agrees. The machine's load average is printed before and
after (timings on a shared machine are not a quiet machine's). Synthetic speech
is not a person in a noisy room: these figures bound what the pipeline does, not
what a user will see. Last line: one-line JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
import zlib
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from pepper_app.core.errors import ConfigError
from pepper_app.session.listening import domain_texts
from pepper_app.speech import synth
from pepper_app.speech.config import ListenConfig
from pepper_app.speech.factory import build_recogniser
from pepper_app.speech.ngram_lm import build_lm
from pepper_app.speech.stream import Final, StreamListener
from pepper_app.speech.types import Recogniser
from pepper_app.speech.wer import normalise, word_error_rate

SPEECH_DIR = Path(__file__).parents[1] / "tests/pepper_app/speech"
HELD_OUT = SPEECH_DIR / "held_out_sentences.txt"
DEV = SPEECH_DIR / "dev_sentences.txt"
EXTRA_FILE = SPEECH_DIR / "extra_held_out_sentences.txt"
LONG = SPEECH_DIR / "long_held_out_sentences.txt"


def _sentences(path: Path) -> tuple[str, ...]:
    return tuple(
        line.strip() for line in path.read_text(encoding="utf-8").splitlines() if line.strip()
    )


EXTRA = _sentences(EXTRA_FILE)
VOICE = synth.Voice("en-us", rate_wpm=150, pitch=50)
VOICES: dict[str, synth.Voice] = {
    "bench": VOICE,
    **{persona: synth.voice_for(persona, 0.0) for persona in synth.PERSONA_VOICES},
}
ENGINES = ("whisper", "pocketsphinx", "pocketsphinx-domain")
EMULATOR_SPEED = 3.0
EMULATOR_WAIT_S = 15.0
EMULATOR_QUIET_S = 1.5
"""Wall seconds without a Heard or partial after which a sentence counts as fully heard."""

CHUNK = 5440  # 170 ms of 16 kHz int16, the robot's buffer
PAD = bytes(16000)  # 0.5 s of silence


def _percentile(values: list[float], q: float) -> float | None:
    return float(np.percentile(values, q)) if values else None


def run_condition(
    recogniser: Recogniser, listen: ListenConfig, clips: list[bytes]
) -> dict[str, Any]:
    """Stream each clip through the listening path; words, latencies and real-time factor.

    Latency is measured as the robot lives it: the clip's 170 ms chunks arrive at
    real-time pace (chunk i at its last sample's audio time), the listener takes
    each one once it has arrived and has finished the one before, and a `Final`
    is ready when the `feed` call that returned it returns. Its latency is that
    moment minus the audio time of the endpointer's end of speech. The arrival
    schedule is simulated (the clip is not played out in real time), the
    processing times are measured, so whatever the listener does while the
    person speaks (partials) and after they stop (endpointing, decoding) counts,
    and the benchmark still runs faster than real time.
    """
    listener = StreamListener(recogniser, listen)
    hypotheses: list[str] = []
    latencies: list[float] = []
    decodes: list[float] = []
    busy = 0.0
    audio = 0.0
    for pcm in clips:
        listener.reset()
        finals: list[Final] = []
        free_at = 0.0
        for offset in range(0, len(pcm), CHUNK):
            chunk = pcm[offset : offset + CHUNK]
            began = time.perf_counter()
            events = listener.feed(chunk)
            if offset + CHUNK >= len(pcm):
                events += listener.flush()
            took = time.perf_counter() - began
            busy += took
            free_at = max(free_at, (offset + len(chunk)) / 32000) + took
            for event in events:
                if isinstance(event, Final):
                    finals.append(event)
                    latencies.append(free_at - event.end_s)
        audio += len(pcm) / 32000
        hypotheses.append(" ".join(f.transcript.text for f in finals))
        decodes += [f.decode_s for f in finals]
    return {
        "hyps": hypotheses,
        "latencies": latencies,
        "decodes": decodes,
        "rtf": busy / audio,
        "early": (listener.early_decodes, listener.early_used),
    }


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


def run_emulator(listen: ListenConfig, sentences: list[str], snr_db: float | None) -> list[str]:
    """What `NaoqiRobot` heard of each sentence through libqi and the emulator at `snr_db`."""
    from hardware.naoqi.config import NaoqiConfig
    from hardware.naoqi.robot import NaoqiRobot
    from hardware.naoqi_emulator.emulator import NaoqiEmulator
    from pepper_app.core.clock import WallClock
    from pepper_app.core.events import Heard, HeardPartial

    hyps: list[str] = []
    with NaoqiEmulator(speed=EMULATOR_SPEED, room_noise_snr_db=snr_db, noise_seed=0) as emulator:
        config = NaoqiConfig(url=emulator.url, min_confidence=0.0, perception_hz=10.0)
        robot = NaoqiRobot(config, WallClock(), listen=listen)
        robot.connect()
        try:
            emulator.person_arrives(1)
            robot.listen(None)
            microphone = emulator.microphone
            for sentence in sentences:
                emulator.person_says(sentence, person_id=1, voice=VOICE)
                heard: list[str] = []
                now = time.monotonic()
                deadline, last_event = now + EMULATOR_WAIT_S, now
                while time.monotonic() < deadline:
                    events = robot.poll_events()
                    if any(isinstance(e, Heard | HeardPartial) for e in events):
                        last_event = time.monotonic()
                    heard += [e.text for e in events if isinstance(e, Heard)]
                    quiet = time.monotonic() - last_event >= EMULATOR_QUIET_S
                    if heard and quiet and not microphone.busy():
                        break
                    time.sleep(0.02)
                hyps.append(" ".join(heard))
            robot.stop_listening()
        finally:
            robot.disconnect()
    return hyps


def _row(truths: list[str], out: dict[str, Any], model: Any) -> dict[str, float | None]:
    wer = word_error_rate(list(zip(truths, out["hyps"], strict=True)))
    mae, agree = affect_cost(truths, out["hyps"], model)

    def ms(values: list[float], q: float) -> float | None:
        value = _percentile(values, q)
        return None if value is None else round(1000 * value, 1)

    return {
        "wer": round(wer, 4),
        "latency_p50_ms": ms(out["latencies"], 50),
        "latency_p95_ms": ms(out["latencies"], 95),
        "finish_p95_ms": ms(out["decodes"], 95),
        "rtf": None if out["rtf"] is None else round(out["rtf"], 4),
        "early_decodes": out["early"][0],
        "early_used": out["early"][1],
        "valence_mae": round(mae, 4),
        "emotion_agreement": round(agree, 4),
    }


def _print_row(name: str, r: dict[str, float | None]) -> None:
    print(
        f"{name:40} {r['wer']:6.3f} {r['latency_p50_ms']!s:>8} {r['latency_p95_ms']!s:>8} "
        f"{r['rtf']!s:>7} {r['finish_p95_ms']!s:>8} {r['valence_mae']:7.3f} "
        f"{r['emotion_agreement']:9.3f}",
        flush=True,
    )


def _load() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0, help="the noise's seed")
    parser.add_argument("--snr-db", type=float, default=10.0, help="the noisy rows' SNR")
    parser.add_argument(
        "--voices",
        default=",".join(VOICES),
        help="comma-separated voices: bench, the personas' names, or 'persona' for all five "
        "(default: all)",
    )
    parser.add_argument(
        "--engines", default=",".join(ENGINES), help="comma-separated engines (default: all)"
    )
    parser.add_argument(
        "--emulator",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="the end-to-end rows through libqi and the NAOqi emulator",
    )
    parser.add_argument(
        "--whisper", type=Path, metavar="DIR", help="Whisper directory (default: tiny.en)"
    )
    parser.add_argument("--vosk", type=Path, metavar="DIR", help="local Vosk model")
    parser.add_argument(
        "--beam-size", type=int, default=None, help="Whisper's beam (default: [listen] beam_size)"
    )
    parser.add_argument(
        "--early-decode-s",
        type=float,
        default=None,
        help="Whisper's early decode after this much pause (default: [listen] early_decode_s; "
        "0: off)",
    )
    parser.add_argument(
        "--long",
        action="store_true",
        help="the held-out sentences of 5-6 s (the latency target's longest) instead",
    )
    parser.add_argument(
        "--dev", action="store_true", help="the dev sentences (for tuning) instead of the held-out"
    )
    args = parser.parse_args()
    personas = [v for v in VOICES if v != "bench"]
    voices = [p for v in args.voices.split(",") if v for p in (personas if v == "persona" else [v])]
    engines = [e for e in args.engines.split(",") if e] + (["vosk"] if args.vosk else [])
    unknown = [v for v in voices if v not in VOICES] + [
        e for e in engines if e not in (*ENGINES, "vosk")
    ]
    if unknown or not voices or not engines:
        sys.stderr.write(
            f"bench_stt: unknown or no voices/engines {unknown}: voices are "
            f"{', '.join(VOICES)} ('persona': all five); engines {', '.join(ENGINES)}\n"
        )
        return 2
    if args.dev and args.long:
        sys.stderr.write("bench_stt: --dev and --long are two sentence sets: choose one\n")
        return 2
    listen = ListenConfig()
    for option, field in (("--beam-size", "beam_size"), ("--early-decode-s", "early_decode_s")):
        value = getattr(args, field)
        if value is None:
            continue
        listen = replace(listen, **{field: value})
        try:
            listen.validate()
        except ConfigError as exc:
            sys.stderr.write(f"bench_stt: {option}: {exc}\n")
            return 2
    if not synth.available():
        sys.stderr.write("bench_stt: espeak-ng is not installed (apt-get install espeak-ng)\n")
        return 3

    import torch

    torch.set_num_threads(1)
    if args.dev:
        chosen, kind = list(_sentences(DEV)), "dev (tuning)"
    elif args.long:
        chosen, kind = list(_sentences(LONG)), "held-out, 5-6 s"
    else:
        chosen, kind = [*_sentences(HELD_OUT), *EXTRA], "held-out"
    load_before = _load()
    print(f"load average (1, 5, 15 min) before: {load_before} on {os.cpu_count()} CPUs")
    t0 = time.perf_counter()
    clips: dict[str, list[bytes]] = {}
    speech_s = 0.0
    for voice in voices:
        # Each voice draws its own noise, so a row does not depend on which others run.
        rng = np.random.default_rng([args.seed, zlib.crc32(voice.encode())])
        speech = [synth.render(s, VOICES[voice]) for s in chosen]
        speech_s = max([speech_s, *(len(pcm) / 32000 for pcm in speech)])
        clips[f"{voice} clean"] = [PAD + pcm + PAD for pcm in speech]
        clips[f"{voice} {args.snr_db:g} dB"] = [
            _noisy(PAD + pcm + PAD, pcm, args.snr_db, rng) for pcm in speech
        ]
    print(
        f"rendered {len(chosen)} {kind} sentences in {len(voices)} voices "
        f"in {time.perf_counter() - t0:.1f} s"
    )

    with tempfile.TemporaryDirectory() as tmp:
        domain_dir = Path(tmp) / "domain"
        texts = domain_texts()
        assert not set(chosen) & set(texts), "a benchmark sentence is in the domain text"
        build_lm(texts, domain_dir)
        configs = {
            "whisper": replace(listen, engine="whisper", model=args.whisper),
            "pocketsphinx": replace(listen, engine="pocketsphinx", domain_lm=False),
            "pocketsphinx-domain": replace(
                listen, engine="pocketsphinx", lm_dir=domain_dir, domain_lm=True
            ),
            "vosk": replace(listen, engine="vosk", model=args.vosk),
        }
        from pepper_app.affect.text import TextAffectModel

        model = TextAffectModel.load_default()
        results: dict[str, dict[str, float | None]] = {}
        print(
            f"{'engine voice noise':40} {'WER':>6} {'lat p50':>8} {'lat p95':>8} {'RTF':>7} "
            f"{'finish95':>8} {'dV MAE':>7} {'emo agree':>9}"
        )
        for engine in engines:
            recogniser = build_recogniser(configs[engine])
            assert recogniser is not None
            for condition, audio in clips.items():
                name = f"{engine} {condition}"
                results[name] = _row(chosen, run_condition(recogniser, listen, audio), model)
                _print_row(name, results[name])
            if args.emulator:
                for noise, snr in (("clean", None), (f"{args.snr_db:g} dB", args.snr_db)):
                    name = f"{engine} emulator {noise}"
                    hyps = run_emulator(configs[engine], chosen, snr)
                    out = {
                        "hyps": hyps,
                        "latencies": [],
                        "decodes": [],
                        "rtf": None,
                        "early": (None, None),
                    }
                    results[name] = _row(chosen, out, model)
                    _print_row(name, results[name])
    load_after = _load()
    print(f"load average (1, 5, 15 min) after: {load_after}")
    summary = {
        "sentences": len(chosen),
        "sentence_set": kind,
        "longest_s": round(speech_s, 2),
        "seed": args.seed,
        "snr_db": args.snr_db,
        "voices": {
            v: f"{VOICES[v].name} -s {VOICES[v].rate_wpm} -p {VOICES[v].pitch}" for v in voices
        },
        "endpointer_window_s": listen.vad_window_s,
        "vad_mode": listen.vad_mode,
        "whisper_beam": listen.beam_size,
        "early_decode_s": listen.early_decode_s,
        "default_engine": listen.engine,
        "cpus": os.cpu_count(),
        "load_before": load_before,
        "load_after": load_after,
        "rows": results,
    }
    print(json.dumps(summary, sort_keys=True))
    return 0


if __name__ == "__main__":
    sys.exit(main())
