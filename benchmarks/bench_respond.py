"""Respond latency of the GPT policy on the default base, per decoding setting, side by side.

    python benchmarks/bench_respond.py [--rounds 2] [--settings 4x24,3x24,2x24,4x16]
        [--threads 2] [--lm gemma3-270m] [--engine auto] [--seed 0]

The policy is built as live (`GptPolicy.from_config`: the LM, its engine, the
MiniLM reward and the coherence ranking term, a warm-up pass) and answers
`LINES` (plain, emotionally clear lines written for this benchmark, not taken
from any corpus the project trains or tunes on), each with the affect the text
model reads from it, as `pepper-app policy respond` does. A setting
``NxT`` is N candidates of at most T new tokens; each answers every line
`--rounds` times with its own seeds. Printed per setting: p50, p95 and max of
`respond` (sampling plus ranking), the same for the process's CPU time per turn
(all its threads: on a busy machine wall time mostly measures the others, CPU
time what a quiet machine would spend, spread over `--threads` cores), the mean
reply length in tokens, and one
reply per line of the first round, so the cost of a setting can be read beside
what it says. Also: the load time (LM, engine, text model, warm-up) and the
machine's load average before and after (other processes share the cores: say
which when quoting a figure). Last line: one-line JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from dataclasses import replace
from typing import Any

LINES = (
    "I just got back from my grandmother's funeral.",
    "I'm so nervous about my job interview tomorrow.",
    "Do you like music? I play the guitar in a band.",
    "I've been feeling lonely since I moved to this city.",
    "My daughter took her first steps today!",
    "The train was late again and I missed my meeting.",
    "Someone scratched my car in the car park and just drove off.",
    "We're going to Italy next week, I can't wait!",
    "What do you do all day?",
    "The milk in the fridge smelled absolutely disgusting.",
    "I heard a strange noise downstairs last night.",
    "Guess what, I got the job!",
)


def _percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    rank = max(0, min(len(ordered) - 1, round(q * (len(ordered) - 1))))
    return ordered[rank]


def _settings(text: str) -> list[tuple[int, int]]:
    out = []
    for item in text.split(","):
        n, _, tokens = item.strip().partition("x")
        out.append((int(n), int(tokens)))
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--settings", default="4x24,3x24,2x24,1x24,4x16,3x16")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--lm", default="gemma3-270m")
    parser.add_argument("--engine", default="auto", choices=("auto", "ctranslate2", "torch"))
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)

    from pepper_app.affect.text import TextAffectModel
    from pepper_app.core.dialogue import PolicyContext
    from pepper_app.policy.config import PolicyConfig
    from pepper_app.policy.gpt import GptPolicy
    from pepper_app.policy.responder import text_affect_reader

    settings = _settings(args.settings)
    load_before = os.getloadavg()[0]
    start = time.perf_counter()
    text_model = TextAffectModel.load_default()
    widest = max(n for n, _ in settings)
    config = PolicyConfig(
        lm=args.lm,
        engine=args.engine,
        engine_threads=args.threads,
        candidates=max(2, widest),
        personalise=False,
    )
    config.validate()
    policy = GptPolicy.from_config(config, seed=args.seed, text_model=text_model)
    load_s = time.perf_counter() - start
    read = text_affect_reader(text_model)
    contexts = [
        PolicyContext(user_id="bench", topic="everyday life", user_text=line, affect=read(line, []))
        for line in LINES
    ]
    print(
        f"lm {args.lm}  engine {'ctranslate2' if policy.engine else 'torch'}  "
        f"threads {args.threads}  load {load_s:.1f} s  load average {load_before:.1f}",
        flush=True,
    )
    rows: list[dict[str, Any]] = []
    base_sampling = policy.sampling
    for n, tokens in settings:
        policy.candidates = n
        policy.max_new_tokens = tokens
        policy.sampling = replace(base_sampling, max_new_tokens=tokens)
        latencies: list[float] = []
        cpu: list[float] = []
        lengths: list[int] = []
        replies: list[str] = []
        for round_ in range(args.rounds):
            for i, ctx in enumerate(contexts):
                policy.reseed(args.seed + 1000 * round_ + i)
                began, began_cpu = time.perf_counter(), time.process_time()
                response = policy.respond(ctx)
                latencies.append(time.perf_counter() - began)
                cpu.append(time.process_time() - began_cpu)
                lengths.append(len(policy.lm.tokenizer(response.text)["input_ids"]))
                if round_ == 0:
                    replies.append(response.text)
        row = {
            "setting": f"{n}x{tokens}",
            "p50_s": round(statistics.median(latencies), 3),
            "p95_s": round(_percentile(latencies, 0.95), 3),
            "max_s": round(max(latencies), 3),
            "cpu_p50_s": round(statistics.median(cpu), 3),
            "cpu_p95_s": round(_percentile(cpu, 0.95), 3),
            "reply_tokens": round(statistics.mean(lengths), 1),
            "turns": len(latencies),
        }
        rows.append(row)
        print(
            f"\n{row['setting']:>6}  p50 {row['p50_s']:.2f} s  p95 {row['p95_s']:.2f} s  "
            f"max {row['max_s']:.2f} s  cpu p50 {row['cpu_p50_s']:.2f} s  "
            f"p95 {row['cpu_p95_s']:.2f} s  reply {row['reply_tokens']} tokens",
            flush=True,
        )
        for line, reply in zip(LINES, replies, strict=True):
            print(f"    {line}\n      -> {reply}")
    load_after = os.getloadavg()[0]
    print("\nsetting   p50     p95     max     cpu p50 cpu p95")
    for row in rows:
        cells = [row[k] for k in ("p50_s", "p95_s", "max_s", "cpu_p50_s", "cpu_p95_s")]
        print(f"{row['setting']:>7}  " + "  ".join(f"{c:.2f} s" for c in cells))
    summary = {
        "bench": "respond",
        "lm": args.lm,
        "engine": "ctranslate2" if policy.engine else "torch",
        "threads": args.threads,
        "load_s": round(load_s, 1),
        "load_average": [round(load_before, 2), round(load_after, 2)],
        "settings": rows,
    }
    sys.stdout.write(json.dumps(summary) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
