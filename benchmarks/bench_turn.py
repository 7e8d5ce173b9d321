"""Live-turn timing: end of the person's speech -> the robot's first word, filler or reply.

Whole simulated sessions (session.xml, the emotion-aware condition) run on the
wall clock, so every tick, affect estimate, policy call and filler takes the
real time it takes on this machine. Per turn the store keeps `first_word_s`
(from the person's words arriving to the robot's first word), `filler_s` (a
filler was said) and the response's source (a rule fallback). The simulator
hears a person the instant they stop speaking; on a robot speech recognition
comes first, so the recogniser's own end of speech -> transcript latency is
added to each turn: measured here with the default recogniser (`[listen]`'s
engine) on sentences espeak-ng speaks (`--asr-ms MS` adds a fixed figure
instead, `--asr-ms 0` none). Each turn gets the next measured latency in turn,
so the p95 is that of the sum, not the sum of p95s.

    python benchmarks/bench_turn.py [--sessions 4] [--turns 6] [--lm ID_OR_DIR]
        [--policy gpt|rules] [--filler-ms MS] [--deadline-ms MS] [--asr-ms MS] [--virtual]

`--lm` picks the GPT policy's base as `[policy] lm` does (default: the
configured one). `--virtual` runs on the fast virtual clock: a check that the
script works, whose times are session-clock seconds, not a measurement. Prints
one line per session, the figures, and a one-line JSON summary last. Exit 2 on
bad arguments, 3 when espeak-ng is missing for the ASR measurement.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from pepper_app.policy.config import PolicyConfig
from pepper_app.policy.lm import default_lm_name
from pepper_app.record.store import SessionStore, TurnRecord
from pepper_app.session.app_config import AppConfig, RuntimeConfig
from pepper_app.session.assembly import NO_RECORD, LaunchOptions, open_session
from pepper_app.speech.config import ListenConfig

TARGET_P95_S = 1.5
PERSONAS = ("enthusiast", "introvert", "skeptic", "empath", "grump")
ASR_SENTENCES = 12


def _bench_stt() -> Any:
    """benchmarks/bench_stt.py as a module (its streaming measurement is reused)."""
    path = Path(__file__).with_name("bench_stt.py")
    spec = importlib.util.spec_from_file_location("bench_stt", path)
    if spec is None or spec.loader is None:
        raise RuntimeError(f"cannot import {path}")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def measure_asr(count: int) -> list[float]:
    """End of speech -> transcript, in seconds, for `count` spoken sentences.

    The default recogniser streams espeak-ng's rendering of the sentences
    bench_stt.py holds out of every shipped text, 170 ms at a time, as on the
    robot (bench_stt.run_condition).
    """
    from pepper_app.speech import synth
    from pepper_app.speech.factory import build_recogniser

    stt = _bench_stt()
    sentences = [s for s in stt.HELD_OUT.read_text(encoding="utf-8").splitlines() if s.strip()]
    sentences = [*sentences, *stt.EXTRA][:count]
    clips = [stt.PAD + synth.render(s, stt.VOICE) + stt.PAD for s in sentences]
    listen = ListenConfig()
    recogniser = build_recogniser(listen)
    if recogniser is None:
        raise SystemExit("bench_turn: [listen] engine is word spotting; pass --asr-ms")
    figures = stt.run_condition(recogniser, listen, clips)
    return [float(x) for x in figures["latencies"]]


def run_sessions(args: argparse.Namespace, tmp: Path) -> list[TurnRecord]:
    """Run the sessions; every stored turn in which the person spoke."""
    turns: list[TurnRecord] = []
    policy = PolicyConfig(
        kind=args.policy,
        lm=args.lm,
        filler_ms=args.filler_ms,
        deadline_ms=args.deadline_ms,
    )
    policy.validate()
    for i in range(args.sessions):
        seed = args.seed + i
        config = AppConfig(
            runtime=RuntimeConfig(
                tree="session", turns=args.turns, seed=seed, realtime=not args.virtual
            ),
            policy=policy,
        )
        db = tmp / f"turn{i}.sqlite"
        options = LaunchOptions(
            backend="sim",
            robot_overrides={"seed": seed, "persona": PERSONAS[i % len(PERSONAS)]},
            record=NO_RECORD,
            db=db,
        )
        started = time.perf_counter()
        with open_session(config, options, out=None) as runtime:
            summary = runtime.run()
        with SessionStore(db) as store:
            stored = store.turns(summary.session_id)
        spoke = [t for t in stored if "first_word_s" in t.extras]
        turns += spoke
        print(
            f"session {i + 1}/{args.sessions} ({options.robot_overrides['persona']}): "
            f"{len(spoke)} turns answered, {summary.status}, "
            f"{time.perf_counter() - started:.0f} s wall",
            file=sys.stderr,
        )
    return turns


def _percentile(values: list[float], q: float) -> float | None:
    return float(np.percentile(values, q)) if values else None


def _ms(seconds: float | None) -> float | None:
    return None if seconds is None else round(1000.0 * seconds, 1)


def summarise(turns: list[TurnRecord], asr: list[float]) -> dict[str, Any]:
    """The figures: first-word p50/p95 without and with recognition, filler and fallback shares."""
    after = [t.extras["first_word_s"] for t in turns]
    total = [a + (asr[i % len(asr)] if asr else 0.0) for i, a in enumerate(after)]
    policy = [t.extras["policy_s"] for t in turns if "policy_s" in t.extras]
    learn = [t.extras["learn_s"] for t in turns if "learn_s" in t.extras]
    affect = [t.extras["affect_s"] for t in turns if "affect_s" in t.extras]
    asked = [t.extras["asked_s"] for t in turns if "asked_s" in t.extras]
    filled = [t.extras["filler_s"] for t in turns if "filler_s" in t.extras]
    n = len(turns)
    fillers = sum("filler_s" in t.extras for t in turns)
    fallbacks = sum(t.response_source.startswith("fallback") for t in turns)
    sources: dict[str, int] = {}
    for t in turns:
        kind = t.response_source.split("(", 1)[0]
        sources[kind] = sources.get(kind, 0) + 1
    p95 = _percentile(total, 95)
    return {
        "turns": n,
        "first_word_after_transcript_p50_ms": _ms(_percentile(after, 50)),
        "first_word_after_transcript_p95_ms": _ms(_percentile(after, 95)),
        "asr_p50_ms": _ms(_percentile(asr, 50)),
        "asr_p95_ms": _ms(_percentile(asr, 95)),
        "first_word_p50_ms": _ms(_percentile(total, 50)),
        "first_word_p95_ms": _ms(p95),
        "target_p95_ms": TARGET_P95_S * 1000.0,
        "target_met": p95 is not None and p95 <= TARGET_P95_S,
        "policy_p50_ms": _ms(_percentile(policy, 50)),
        "policy_p95_ms": _ms(_percentile(policy, 95)),
        "asked_p50_ms": _ms(_percentile(asked, 50)),
        "asked_p95_ms": _ms(_percentile(asked, 95)),
        "filler_at_p50_ms": _ms(_percentile(filled, 50)),
        "filler_at_p95_ms": _ms(_percentile(filled, 95)),
        "affect_p50_ms": _ms(_percentile(affect, 50)),
        "affect_p95_ms": _ms(_percentile(affect, 95)),
        "learn_p50_ms": _ms(_percentile(learn, 50)),
        "learn_p95_ms": _ms(_percentile(learn, 95)),
        "filler_share": round(fillers / n, 3) if n else None,
        "fallback_share": round(fallbacks / n, 3) if n else None,
        "sources": sources,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sessions", type=int, default=4, help="simulated sessions")
    parser.add_argument("--turns", type=int, default=6, help="turn budget per session")
    parser.add_argument("--seed", type=int, default=0, help="the first session's seed")
    parser.add_argument("--policy", choices=("gpt", "rules"), default="gpt")
    parser.add_argument("--lm", default=None, help="the GPT policy's base ([policy] lm)")
    parser.add_argument("--filler-ms", type=float, default=PolicyConfig().filler_ms)
    parser.add_argument("--deadline-ms", type=float, default=PolicyConfig().deadline_ms)
    parser.add_argument(
        "--asr-ms", type=float, default=None, help="a fixed recognition latency instead"
    )
    parser.add_argument(
        "--virtual", action="store_true", help="the fast virtual clock (a check, not a timing)"
    )
    args = parser.parse_args(argv)
    for name in ("sessions", "turns"):
        if getattr(args, name) < 1:
            parser.error(f"--{name} must be >= 1")
    if args.asr_ms is not None and not 0.0 <= args.asr_ms <= 10_000.0:
        parser.error("--asr-ms must be in [0, 10000]")
    from pepper_app.core.errors import ConfigError

    try:
        PolicyConfig(filler_ms=args.filler_ms, deadline_ms=args.deadline_ms).validate()
    except ConfigError as exc:
        parser.error(str(exc))
    if args.asr_ms is None:
        from pepper_app.speech import synth

        if not synth.available():
            sys.stderr.write("bench_turn: espeak-ng is not installed (or pass --asr-ms)\n")
            return 3
        asr = measure_asr(ASR_SENTENCES)
    else:
        asr = [args.asr_ms / 1000.0]
    with tempfile.TemporaryDirectory() as tmp:
        turns = run_sessions(args, Path(tmp))
    figures = summarise(turns, asr)
    load = os.getloadavg()[0]
    clock = "virtual (not a timing)" if args.virtual else "wall"
    lm = (args.lm or default_lm_name()) if args.policy == "gpt" else None
    print(f"policy {args.policy} (lm {lm}), clock {clock}, load {load:.1f}")
    print(
        f"filler at {args.filler_ms:.0f} ms, deadline {args.deadline_ms:.0f} ms; "
        f"{figures['turns']} turns"
    )
    print(
        f"first word after the transcript p50/p95: "
        f"{figures['first_word_after_transcript_p50_ms']} / "
        f"{figures['first_word_after_transcript_p95_ms']} ms"
    )
    print(f"recognition p50/p95: {figures['asr_p50_ms']} / {figures['asr_p95_ms']} ms")
    print(
        f"end of speech -> first word p50/p95: {figures['first_word_p50_ms']} / "
        f"{figures['first_word_p95_ms']} ms (target p95 <= {TARGET_P95_S * 1000:.0f} ms: "
        f"{'met' if figures['target_met'] else 'NOT met'})"
    )
    print(
        f"the person's wait when the policy was asked p50/p95: "
        f"{figures['asked_p50_ms']} / {figures['asked_p95_ms']} ms; "
        f"when the filler began: {figures['filler_at_p50_ms']} / {figures['filler_at_p95_ms']} ms"
    )
    print(f"policy p50/p95: {figures['policy_p50_ms']} / {figures['policy_p95_ms']} ms")
    print(
        f"before the answer: affect estimate p50/p95 {figures['affect_p50_ms']} / "
        f"{figures['affect_p95_ms']} ms, learning {figures['learn_p50_ms']} / "
        f"{figures['learn_p95_ms']} ms"
    )
    print(
        f"turns with a filler: {figures['filler_share']}, with a rule fallback: "
        f"{figures['fallback_share']} (answered by {figures['sources']})"
    )
    summary = {
        "policy": args.policy,
        "lm": lm,
        "clock": "virtual" if args.virtual else "wall",
        "load": round(load, 1),
        "filler_ms": args.filler_ms,
        "deadline_ms": args.deadline_ms,
        **figures,
    }
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
