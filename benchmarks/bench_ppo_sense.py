"""Does offline PPO learn to make sense? A checkpoint against the model it started from.

    nice python benchmarks/bench_ppo_sense.py --ppo runs/ppo
    nice python benchmarks/bench_ppo_sense.py --ppo runs/ppo --candidates 4 --n-corpus 60

The held-out utterances of `bench_dialogue` (the corpus's `held_out` split and the
simulator's bank, with their labelled emotion and topic) are answered by the
untrained embedded model and by the `policy train` checkpoint, each through the
live safety cascade (`pepper_app.policy.responder`), the person's affect read from
their words by the text model. By default each policy speaks its first sample
(`--candidates 1`, no coherence ranking term): the figures show what PPO taught
the generator itself, not what the ranking repairs. Per policy:

- reward: the psychological reward of the reply (the MiniLM reward model), what
  `policy train` optimises;
- dV new / dV old: the simulator's appraisal (`sim.appraisal.appraise`) of the
  reply by a person of each persona (mean over personas) who said the utterance
  and feels its labelled emotion, with the relevance and congruence terms (new,
  what the simulated people apply since issue 13) and without them (old);
- congruence: share of replies whose stance (phrases, else the text emotion
  model's reading; `quality.stance`) suits the labelled emotion
  (`quality.congruent`), as in `bench_dialogue`;
- margin: relevance margin (`quality.relevance`: plain-MiniLM cosine of each
  utterance with its reply minus with a re-paired reply).

Printed: both rows, then PPO minus untrained with 95% confidence intervals (paired
t over utterances for the per-reply figures; paired bootstrap over utterances for
the margin), a few example exchanges, and a one-line JSON summary last.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from bench_dialogue import Item, answer_all, held_out, ppo_summary, weighted, with_affect
from scipy import stats as scipy_stats

from pepper_app.affect.text import TextAffectModel
from pepper_app.policy import quality
from pepper_app.policy.coherence import embed
from pepper_app.policy.config import PolicyConfig
from pepper_app.policy.factory import build_policy
from pepper_app.policy.reward import MiniLMRewardModel
from sim.appraisal import appraise
from sim.personas import PERSONAS
from sim.sense import semantic_relate

BOOTSTRAP = 2000


def per_reply(items: list[Item], replies: list[str], text_model: TextAffectModel) -> dict:
    """Per-reply figures: reward, appraisal dV (new and old terms), congruence (0/1)."""
    reward = MiniLMRewardModel(text_model).score(replies)
    probs, _ = text_model.predict_arrays(replies)
    fits = [
        float(quality.congruent(it.emotion, quality.stance(r, p.tolist())))
        for it, r, p in zip(items, replies, probs, strict=True)
    ]
    new, old = [], []
    for it, reply in zip(items, replies, strict=True):
        ctx = it.context
        robot = [t.text for t in ctx.history if t.speaker == "robot"]
        previous = robot[-1] if robot else None
        new.append(
            statistics.fmean(
                appraise(
                    reply,
                    p,
                    ctx.topic,
                    previous,
                    said=ctx.user_text,
                    emotion=it.emotion,
                    relate=semantic_relate,
                )[0]
                for p in PERSONAS.values()
            )
        )
        old.append(
            statistics.fmean(appraise(reply, p, ctx.topic, previous)[0] for p in PERSONAS.values())
        )
    return {"reward": reward, "dv_new": new, "dv_old": old, "congruence": fits}


def paired_t(a: list[float], b: list[float]) -> tuple[float, float]:
    """Mean of a - b and the half-width of its 95% t interval."""
    diffs = [x - y for x, y in zip(a, b, strict=True)]
    n = len(diffs)
    half = scipy_stats.t.ppf(0.975, n - 1) * statistics.stdev(diffs) / math.sqrt(n)
    return statistics.fmean(diffs), float(half)


def margin_diff(
    users: np.ndarray, a: np.ndarray, b: np.ndarray, seed: int
) -> tuple[float, float, float, tuple[float, float]]:
    """Relevance margins of replies `a` and `b` to `users`, a - b, and its bootstrap 95% CI."""
    ma = quality.relevance(users, a, seed=seed).margin
    mb = quality.relevance(users, b, seed=seed).margin
    rng = np.random.default_rng(seed)
    n = users.shape[0]
    draws = []
    for _ in range(BOOTSTRAP):
        idx = rng.choice(n, size=n, replace=True)
        draws.append(
            quality.relevance(users[idx], a[idx], seed=seed).margin
            - quality.relevance(users[idx], b[idx], seed=seed).margin
        )
    low, high = np.percentile(draws, [2.5, 97.5])
    return ma, mb, ma - mb, (float(low), float(high))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--ppo", type=Path, required=True, help="a `policy train` --out directory")
    parser.add_argument("--n-corpus", type=int, default=100, help="held-out corpus exchanges")
    parser.add_argument("--n-bank", type=int, default=50, help="held-out simulator bank lines")
    parser.add_argument(
        "--candidates",
        type=int,
        default=1,
        help="responses sampled per turn (1: the first sample; more: ranked as --weights)",
    )
    parser.add_argument(
        "--weights",
        default="0,0,0",
        help="the coherence ranking term's R,C,F weights with --candidates > 1 "
        "(default 0,0,0: the reward model ranks)",
    )
    parser.add_argument("--examples", type=int, default=4, help="example exchanges shown")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    if not (args.ppo / "policy").is_dir():
        parser.error(f"--ppo {args.ppo}: no policy/ inside (not a `policy train` --out directory)")
    if not 1 <= args.candidates <= 16:
        parser.error(f"--candidates {args.candidates}: expected an integer in 1..16")
    if args.n_corpus + args.n_bank < 3:
        parser.error("--n-corpus + --n-bank: expected at least 3 utterances")
    try:
        rel, cong, flu = (float(w) for w in args.weights.split(","))
    except ValueError:
        parser.error(f"--weights {args.weights!r}: expected three numbers R,C,F")

    items = held_out(args.n_corpus, args.n_bank, args.seed)
    text_model = TextAffectModel.load_default()
    contexts = [with_affect(item, "text", text_model) for item in items]
    print(f"PPO checkpoint {args.ppo}: {ppo_summary(args.ppo)}", flush=True)
    print(
        f"{len(items)} held-out utterances, candidates {args.candidates}, weights {args.weights}",
        flush=True,
    )
    base = weighted(
        PolicyConfig(candidates=args.candidates, personalise=False, deadline_ms=60_000.0),
        rel,
        cong,
        flu,
    )
    setups = [("untrained", base), ("PPO", replace(base, lm=str(args.ppo / "policy")))]
    replies: dict[str, list[str]] = {}
    figures: dict[str, dict[str, list[float]]] = {}
    for name, config in setups:
        policy = build_policy(config, seed=args.seed, user_id="bench", text_model=text_model)
        replies[name] = [r.response for r in answer_all(policy, contexts)]
        figures[name] = per_reply(items, replies[name], text_model)

    users = embed([it.context.user_text for it in items])
    ma, mb, mdiff, (mlow, mhigh) = margin_diff(
        users, embed(replies["PPO"]), embed(replies["untrained"]), args.seed
    )
    keys = ("reward", "dv_new", "dv_old", "congruence")
    print(f"\n{'policy':<10} {'reward':>7} {'dV new':>8} {'dV old':>8} {'cong':>6} {'margin':>7}")
    for name, margin in (("untrained", mb), ("PPO", ma)):
        m = {k: statistics.fmean(v) for k, v in figures[name].items()}
        print(
            f"{name:<10} {m['reward']:>7.3f} {m['dv_new']:>+8.4f} {m['dv_old']:>+8.4f} "
            f"{m['congruence']:>6.1%} {margin:>7.3f}"
        )
    diffs = {k: paired_t(figures["PPO"][k], figures["untrained"][k]) for k in keys}
    print("\nPPO - untrained (95% CI over utterances):")
    for k in keys:
        print(f"  {k:<10} {diffs[k][0]:+.4f} +- {diffs[k][1]:.4f}")
    print(f"  {'margin':<10} {mdiff:+.4f} [{mlow:+.4f}, {mhigh:+.4f}] (bootstrap)")
    print("\nexamples:")
    for i in np.linspace(0, len(items) - 1, max(1, args.examples)).astype(int).tolist():
        print(f"  [{items[i].emotion}] {items[i].context.user_text}")
        for name in replies:
            print(f"      {name}: {replies[name][i]}")

    summary: dict[str, Any] = {
        "bench": "ppo_sense",
        "ppo": str(args.ppo),
        "n": len(items),
        "candidates": args.candidates,
        "weights": args.weights,
        **{
            f"{name}_{k}": statistics.fmean(figures[name][k])
            for name in ("untrained", "PPO")
            for k in keys
        },
        "untrained_margin": mb,
        "PPO_margin": ma,
        **{f"diff_{k}": diffs[k][0] for k in keys},
        **{f"diff_{k}_ci95": diffs[k][1] for k in keys},
        "diff_margin": mdiff,
        "diff_margin_ci95": [mlow, mhigh],
    }
    print(json.dumps(summary, sort_keys=True), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
