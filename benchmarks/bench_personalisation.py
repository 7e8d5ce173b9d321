"""Online personalisation on the simulator: personalised vs non-personalised GPT policy.

    nice python benchmarks/bench_personalisation.py --seeds 10 --persona introvert --jobs 2
    python benchmarks/bench_personalisation.py --combine seed-*.txt  # runs made apart

For each seed, two whole sessions run through the public runtime
(`pepper_app.session.assembly.run_session`, the session tree, the sim backend, the embedded
model) with the same persona and seed: one with `[policy] personalise = true`
(the Learn leaf's online PPO steps on the user's reactions), one with it off.
The outcome is the simulated person's mean valence over turns 31-40 (the sim's
own state, read after every turn, so estimator errors cannot flatter either
side); the fused valence the robot estimated is reported alongside, and so is
the simulator's appraisal (dV) of the responses spoken in the window: how well
they suit the person, free of where the conversation's topics wandered. Every
appraisal figure is the person's own (`AppraisalTap`): their appraisal, with
the relevance and congruence terms the sim robot's person has (`[robot.sim]
notice_sense`), in their context at the moment they hear the response (their
last line, their emotion, the topic as they hear it), before noise. Printed:
per-seed values, the mean paired difference with a 95% t confidence interval,
and a one-line JSON summary last.

Both conditions sample `--candidates` responses per turn (the `[policy]`
default): the personalised one ranks them by the user's preference model once it
is ready, the other always by the global MiniLM reward model.
`--baseline-candidates 1` compares against a policy that speaks its first sample
(no ranking at all) instead.

The ranking itself is measured directly too: on every turn where a condition
ranked its candidates (the personalised one: by the user's preference model), the
simulator's appraisal dV of the response it chose minus the mean dV of the
distinct candidates it chose from, i.e. the gain over a random pick among the very
same responses. This paired figure is free of the topic wandering that makes
session valence vary by +-0.3 between seeds, so it shows whether a ranking has
learnt the person's taste long before the valence difference can.

The runtime runs on a virtual clock, but two things in it follow the wall
clock, so on a busy CPU the same seed gave different sessions: the Respond
deadline (300 ms turned some GPT turns into rule-based fallbacks at random), and
the tick's wait slice (while the policy worker runs, the tree ticks every
1/tick_hz wall seconds and each tick advances the virtual clock, so the simulated
person's valence decays toward baseline for as long as the CPU takes; an online
PPO update of ~1 s thus cost the personalised condition ~1 s of decay per turn).
The benchmark raises the deadline to DEADLINE_MS and the wait slice to the same
(both printed), so a tick waits for the worker and every session is a function
of its seed alone: the pairs are comparable and personalisation's compute is
not charged as simulated time.
`--jobs` runs seeds in parallel processes (each on one torch thread).
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import tempfile
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace
from functools import partial
from multiprocessing import get_context
from pathlib import Path
from typing import Any

from scipy import stats as scipy_stats

from pepper_app.affect.config import AffectConfig
from pepper_app.core.dialogue import PolicyContext, PolicyResponse
from pepper_app.policy.config import PolicyConfig
from pepper_app.session.app_config import RewardConfig
from sim.human import SimHuman

DEADLINE_MS = 60_000.0


def run_one(
    persona: str,
    seed: int,
    personalise: bool,
    turns: int,
    workdir: Path,
    lm: str | None,
    candidates: int,
    fusion: str = "decision",
    reaction: str = "change",
) -> dict:
    from pepper_app.session.app_config import AppConfig
    from pepper_app.session.assembly import NO_RECORD, LaunchOptions, run_session
    from pepper_app.session.runtime import Runtime

    base = AppConfig()
    tag = "on" if personalise else "off"
    config = replace(
        base,
        affect=replace(base.affect, fusion=fusion),
        reward=replace(base.reward, reaction=reaction),
        runtime=replace(
            base.runtime, turns=turns, seed=seed, user_id=f"{persona}-{seed}", max_session_s=1e5
        ),
        policy=replace(
            base.policy,
            kind="gpt",
            lm=lm,
            personalise=personalise,
            candidates=candidates,
            deadline_ms=DEADLINE_MS,
            users_dir=workdir / f"users-{tag}-{seed}",
        ),
    )
    options = LaunchOptions(
        backend="sim",
        robot_overrides={"persona": persona, "seed": seed},
        record=NO_RECORD,
        db=workdir / f"sessions-{tag}.sqlite",
    )
    true_valence: list[float] = []
    choices: list[dict[str, Any]] = []
    taps: list[AppraisalTap] = []

    def after_tick(rt: Runtime) -> None:
        humans = getattr(rt.robot, "humans", [])
        if len(rt.turns) > len(true_valence) and humans:
            true_valence.append(statistics.fmean(h.valence for h in humans))

    def prepare(rt: Runtime) -> None:
        rt.services.settings = replace(rt.services.settings, wait_slice_s=DEADLINE_MS / 1000.0)
        rt.on_tick(after_tick)
        taps.extend(AppraisalTap(h) for h in getattr(rt.robot, "humans", []))
        policy = rt.services.policy
        respond = policy.respond

        def recording_respond(ctx: PolicyContext) -> PolicyResponse:
            response = respond(ctx)
            choice = {
                "turn": ctx.turn_index,
                "texts": [response.text, *(text for text, _ in response.alternatives)],
                "ranked": response.predicted_reward is not None,
                "by_preference": bool(response.extras.get("ranked_by_preference")),
                "dvs": None,
            }
            choices.append(choice)
            for tap in taps:
                tap.offer(choice)
            return response

        policy.respond = recording_respond  # type: ignore[method-assign]

    summary = run_session(config, options, out=None, prepare=prepare)
    from pepper_app.record.store import SessionStore

    with SessionStore(options.db) as store:  # type: ignore[arg-type]
        records = store.turns(summary.session_id)
    estimated = [
        float(r.user_affect["valence"])  # type: ignore[arg-type]
        for r in records
        if r.user_affect is not None
    ]
    return {
        "turns": summary.turns,
        "fallbacks": summary.fallbacks,
        "true_valence": true_valence,
        "estimated_valence": estimated,
        "spoken": heard_turns([r.robot_text for r in records], taps[0].heard if taps else []),
        "ranking_gain": ranking_gain(choices, personalise),
    }


class AppraisalTap:
    """Scores responses by a simulated person's own appraisal as they hear them.

    Wraps `human.hear`: when the person hears an utterance, after settling to
    that time (as `hear` does first), it records `human.judge` of it, the dV the
    person is about to feel before noise, and, when the utterance is the first
    text of the choice last `offer`ed, the person's dV of each distinct candidate
    of that choice in the very same state (`choice["dvs"]`, in first-seen order).
    Then the person hears as before. `hear` runs on the simulator's tick thread
    and `offer` on the policy worker, one after the other per turn.
    """

    def __init__(self, human: SimHuman) -> None:
        self.human = human
        self.heard: list[Heard] = []
        self._pending: dict[str, Any] | None = None
        self._hear = human.hear
        human.hear = self._hearing  # type: ignore[method-assign]

    def offer(self, choice: dict[str, Any]) -> None:
        """The candidates (`choice["texts"]`, the chosen one first) of the next response."""
        self._pending = choice

    def _hearing(self, utterance: str, t: float) -> tuple[float, float]:
        human = self.human
        human.settle(t)
        self.heard.append(
            Heard(utterance, human.judge(utterance)[0], human.last_said, human.emotion)
        )
        choice = self._pending
        if choice is not None and choice["texts"][0] == utterance:
            texts = list(dict.fromkeys(choice["texts"]))
            choice["dvs"] = [self.human.judge(text)[0] for text in texts]
            self._pending = None
        return self._hear(utterance, t)


def ranking_gain(choices: list[dict[str, Any]], personalised: bool) -> list[float]:
    """Per ranked, heard turn (by the preference model when `personalised`, else by
    the global reward model): the chosen response's dV minus its distinct candidates'
    mean dV, both by the person's appraisal when they heard it (`AppraisalTap`)."""
    out = []
    for c in choices:
        dvs = c["dvs"]
        if dvs is None or len(dvs) < 2 or not c["ranked"] or c["by_preference"] != personalised:
            continue
        out.append(dvs[0] - statistics.fmean(dvs))
    return out


@dataclass(frozen=True)
class Heard:
    """One utterance as the person heard it: its dV before noise, their last line, emotion."""

    utterance: str
    dv: float
    said: str | None
    emotion: str


def heard_turns(spoken: list[str], heard: list[Heard]) -> list[Heard | None]:
    """How the person heard each turn's response, per turn.

    `spoken` is the turns' robot texts in order, `heard` what an `AppraisalTap`
    recorded in order (greetings and other lines included); a turn's response is
    matched to the next heard utterance with its text, and is None when the
    person did not hear it (they had left, it was interrupted). The dV is a
    direct reading of how well the responses suit the person: the valence a
    session reaches also depends on where the topics wandered, which differs
    between two sessions as soon as they say different things.
    """
    out: list[Heard | None] = []
    at = 0
    for text in spoken:
        match = next((i for i in range(at, len(heard)) if heard[i].utterance == text), None)
        out.append(None if match is None else heard[match])
        at = at if match is None else match + 1
    return out


def coherence(turns: list[Heard | None], seed: int) -> tuple[float | None, float | None]:
    """(congruence share, relevance margin) of the heard responses among `turns`.

    Congruence: `quality.congruent` of the person's emotion and the response's
    stance read from phrases (`quality.stance`, as the appraisal reads it).
    Relevance: `quality.relevance` of the person's last line and the response
    under plain MiniLM (`coherence.embed`, the appraisal's encoder), paired minus
    seeded re-paired cosine; None with fewer than two such pairs.
    """
    from pepper_app.policy.coherence import embed
    from pepper_app.policy.quality import congruent, relevance, stance

    heard = [h for h in turns if h is not None]
    if not heard:
        return None, None
    share = statistics.fmean(float(congruent(h.emotion, stance(h.utterance))) for h in heard)
    pairs = [(h.said, h.utterance) for h in heard if h.said]
    if len(pairs) < 2:
        return share, None
    said, replies = embed([p[0] for p in pairs]), embed([p[1] for p in pairs])
    return share, relevance(said, replies, seed=seed).margin


def run_pair(
    persona: str,
    turns: int,
    window: tuple[int, int],
    lm: str | None,
    candidates: tuple[int, int],
    fusion: str,
    reaction: str,
    seed: int,
) -> dict[str, Any]:
    """The personalised and the non-personalised session of one seed, side by side."""
    first, last = window
    with tempfile.TemporaryDirectory(prefix="bench-personalisation-") as tmp:
        on = run_one(persona, seed, True, turns, Path(tmp), lm, candidates[0], fusion, reaction)
        off = run_one(persona, seed, False, turns, Path(tmp), lm, candidates[1], fusion, reaction)
    on_coherence = coherence(on["spoken"][first - 1 : last], seed)
    off_coherence = coherence(off["spoken"][first - 1 : last], seed)
    row = {
        "seed": seed,
        "on": window_mean(on["true_valence"], first, last),
        "off": window_mean(off["true_valence"], first, last),
        "on_est": window_mean(on["estimated_valence"], first, last),
        "off_est": window_mean(off["estimated_valence"], first, last),
        "on_dv": heard_mean(on["spoken"], first, last),
        "off_dv": heard_mean(off["spoken"], first, last),
        "on_gain": statistics.fmean(on["ranking_gain"]) if on["ranking_gain"] else None,
        "off_gain": statistics.fmean(off["ranking_gain"]) if off["ranking_gain"] else None,
        "ranked_turns": (len(on["ranking_gain"]), len(off["ranking_gain"])),
        "on_congruence": on_coherence[0],
        "off_congruence": off_coherence[0],
        "on_margin": on_coherence[1],
        "off_margin": off_coherence[1],
        "turns": (on["turns"], off["turns"]),
        "fallbacks": (on["fallbacks"], off["fallbacks"]),
    }
    print(
        f"seed {seed}: valence turns {first}-{last} personalised {row['on']}, "
        f"not {row['off']} (estimated {row['on_est']} vs {row['off_est']}; "
        f"appraisal dV of the responses {row['on_dv']} vs {row['off_dv']}); "
        f"ranking gain {row['on_gain']} vs {row['off_gain']} over {row['ranked_turns']} "
        f"ranked turns; congruence {row['on_congruence']} vs {row['off_congruence']}, relevance "
        f"margin {row['on_margin']} vs {row['off_margin']}; turns {row['turns']}, "
        f"fallbacks {row['fallbacks']}",
        flush=True,
    )
    return row


def window_mean(values: list[float], first: int, last: int) -> float | None:
    """Mean over turns first..last (1-based, inclusive); None when the session ended early."""
    window = values[first - 1 : last]
    return statistics.fmean(window) if len(window) == last - first + 1 else None


def heard_mean(turns: list[Heard | None], first: int, last: int) -> float | None:
    """Mean dV over the heard turns among first..last (1-based); None when none was heard."""
    heard = [h.dv for h in turns[first - 1 : last] if h is not None]
    return statistics.fmean(heard) if heard else None


def mean_ci(diffs: list[float]) -> tuple[float, float]:
    n = len(diffs)
    mean = statistics.fmean(diffs)
    if n < 2:
        return mean, math.nan
    half = scipy_stats.t.ppf(0.975, n - 1) * statistics.stdev(diffs) / math.sqrt(n)
    return mean, float(half)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--turns", type=int, default=40)
    parser.add_argument("--window", type=int, nargs=2, default=(31, 40), metavar=("FIRST", "LAST"))
    parser.add_argument("--persona", default="introvert")
    parser.add_argument("--jobs", type=int, default=1, help="seeds run in parallel")
    parser.add_argument("--lm", default=None, help="LM directory or id (default: embedded)")
    default_candidates = PolicyConfig().candidates
    parser.add_argument(
        "--candidates",
        type=int,
        default=default_candidates,
        help=f"responses sampled per turn (default: [policy] candidates, {default_candidates})",
    )
    parser.add_argument(
        "--baseline-candidates",
        type=int,
        default=None,
        help="the non-personalised policy's candidates (default: --candidates); with 1 it "
        "speaks its first sample instead of the global reward model's pick",
    )
    parser.add_argument(
        "--fusion",
        choices=("decision", "feature", "model"),
        default=AffectConfig().fusion,
        help="[affect] fusion for both conditions (what the Learn score is read from)",
    )
    parser.add_argument(
        "--reaction",
        choices=("change", "level", "valence-change"),
        default=RewardConfig().reaction,
        help="[reward] reaction for both conditions (how Learn scores a reaction)",
    )
    parser.add_argument(
        "--combine",
        nargs="+",
        metavar="FILE",
        help="summarise the per-seed rows of earlier runs' output files (their JSON lines) "
        "instead of running, e.g. two halves of the seeds run apart",
    )
    args = parser.parse_args()
    first, last = args.window
    if not 1 <= first <= last <= args.turns:
        parser.error(f"--window {first} {last}: expected 1 <= FIRST <= LAST <= --turns")
    if args.jobs < 1:
        parser.error(f"--jobs {args.jobs}: expected an integer >= 1")
    baseline = args.candidates if args.baseline_candidates is None else args.baseline_candidates
    for flag, value in (("--candidates", args.candidates), ("--baseline-candidates", baseline)):
        if not 1 <= value <= 16:
            parser.error(f"{flag} {value}: expected an integer in 1..16")
    if args.combine:
        try:
            rows, settings = combine(args.combine)
        except ValueError as e:
            parser.error(str(e))
        print(f"combined {len(rows)} seeds from {', '.join(args.combine)}: {settings}", flush=True)
    else:
        print(
            f"persona {args.persona}, seeds {args.first_seed}..{args.first_seed + args.seeds - 1}, "
            f"{args.turns} turns, Respond deadline and tick wait slice {DEADLINE_MS:.0f} ms "
            "(deterministic per seed), "
            f"candidates personalised {args.candidates} / not {baseline}, fusion {args.fusion}, "
            f"reaction {args.reaction}, "
            f"{args.jobs} jobs",
            flush=True,
        )
        rows = run_seeds(args, (first, last), baseline)
        settings = {
            "persona": args.persona,
            "window": [first, last],
            "candidates": args.candidates,
            "baseline_candidates": baseline,
            "fusion": args.fusion,
            "reaction": args.reaction,
        }
    summarise(rows, settings)
    return 0


SETTINGS = ("persona", "window", "candidates", "baseline_candidates", "fusion", "reaction")


def combine(paths: list[str]) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """The per-seed rows and settings of earlier runs' JSON lines (the last line of each file).

    Raises:
        ValueError: no file, a file is unreadable or not this benchmark's output,
            the runs' settings differ, or a seed occurs twice.
    """
    rows: list[dict[str, Any]] = []
    settings: dict[str, Any] | None = None
    for path in paths:
        try:
            lines = Path(path).read_text().strip().splitlines()
            summary = json.loads(lines[-1])
        except (OSError, IndexError, json.JSONDecodeError) as e:
            raise ValueError(f"--combine {path}: no JSON summary line ({e})") from None
        if not isinstance(summary, dict) or summary.get("bench") != "personalisation":
            raise ValueError(f"--combine {path}: not a bench_personalisation summary")
        these = {k: summary.get(k) for k in SETTINGS}
        if settings is not None and these != settings:
            raise ValueError(f"--combine {path}: settings {these} differ from {settings}")
        settings = these
        rows.extend(summary["per_seed"])
    seeds = [r["seed"] for r in rows]
    if len(set(seeds)) != len(seeds):
        raise ValueError(f"--combine: a seed occurs twice ({sorted(seeds)})")
    if settings is None:
        raise ValueError("--combine: no file given")
    return rows, settings


def run_seeds(args: argparse.Namespace, window: tuple[int, int], baseline: int) -> list[dict]:
    """Each seed's `run_pair` row, in `--jobs` processes."""
    seeds = list(range(args.first_seed, args.first_seed + args.seeds))
    work = partial(
        run_pair,
        args.persona,
        args.turns,
        window,
        args.lm,
        (args.candidates, baseline),
        args.fusion,
        args.reaction,
    )
    if args.jobs > 1:
        with ProcessPoolExecutor(args.jobs, mp_context=get_context("spawn")) as pool:
            return list(pool.map(work, seeds))
    return [work(seed) for seed in seeds]


def summarise(rows: list[dict[str, Any]], settings: dict[str, Any]) -> None:
    """Print the paired differences with 95% CIs, then the one-line JSON summary."""
    first, last = settings["window"]
    paired = [r for r in rows if r["on"] is not None and r["off"] is not None]
    summary: dict[str, Any] = {
        "bench": "personalisation",
        **settings,
        "seeds": len(rows),
        "complete_pairs": len(paired),
        "deadline_ms": DEADLINE_MS,
        "wait_slice_ms": DEADLINE_MS,
        "per_seed": rows,
    }
    if paired:
        diff, half = mean_ci([r["on"] - r["off"] for r in paired])
        est_pairs = [r for r in paired if r["on_est"] is not None and r["off_est"] is not None]
        est_diff, est_half = mean_ci([r["on_est"] - r["off_est"] for r in est_pairs] or [math.nan])
        dv_pairs = [r for r in paired if r["on_dv"] is not None and r["off_dv"] is not None]
        dv_diff, dv_half = mean_ci([r["on_dv"] - r["off_dv"] for r in dv_pairs] or [math.nan])
        gains = {
            side: mean_ci([r[side] for r in rows if r[side] is not None] or [math.nan])
            for side in ("on_gain", "off_gain")
        }
        sense = {}
        for name in ("congruence", "margin"):
            both = [
                r for r in paired if r[f"on_{name}"] is not None and r[f"off_{name}"] is not None
            ]
            sense[name] = (
                statistics.fmean(r[f"on_{name}"] for r in both) if both else math.nan,
                statistics.fmean(r[f"off_{name}"] for r in both) if both else math.nan,
                *mean_ci([r[f"on_{name}"] - r[f"off_{name}"] for r in both] or [math.nan]),
            )
        summary.update(
            {
                "ranking_gain": gains["on_gain"][0],
                "ranking_gain_ci95": gains["on_gain"][1],
                "baseline_ranking_gain": gains["off_gain"][0],
                "baseline_ranking_gain_ci95": gains["off_gain"][1],
                "personalised_valence": statistics.fmean(r["on"] for r in paired),
                "baseline_valence": statistics.fmean(r["off"] for r in paired),
                "diff": diff,
                "diff_ci95": half,
                "estimated_diff": est_diff,
                "estimated_diff_ci95": est_half,
                "spoken_dv_diff": dv_diff,
                "spoken_dv_diff_ci95": dv_half,
                "target_met": bool(diff - half > 0.0),
                **{
                    f"{key}{name}": sense[name][i]
                    for name in ("congruence", "margin")
                    for i, key in enumerate(("personalised_", "baseline_", "diff_"))
                },
                **{f"diff_{name}_ci95": sense[name][3] for name in ("congruence", "margin")},
            }
        )
        print(
            f"personalised - not personalised, true valence over turns {first}-{last}: "
            f"{diff:+.3f} +- {half:.3f} (95% CI, {len(paired)} seeds); "
            f"estimated valence {est_diff:+.3f} +- {est_half:.3f}; "
            f"appraisal dV of the responses {dv_diff:+.4f} +- {dv_half:.4f}"
        )
        print(
            "ranking gain over a random pick among the same candidates (appraisal dV, mean of "
            f"per-seed means): personalised (preference model) {gains['on_gain'][0]:+.4f} +- "
            f"{gains['on_gain'][1]:.4f}, not personalised (global reward model) "
            f"{gains['off_gain'][0]:+.4f} +- {gains['off_gain'][1]:.4f}"
        )
        print(
            f"coherence of the responses heard over turns {first}-{last} (person's emotion and "
            f"last line): congruence personalised {sense['congruence'][0]:.3f}, not "
            f"{sense['congruence'][1]:.3f}, diff {sense['congruence'][2]:+.3f} +- "
            f"{sense['congruence'][3]:.3f}; relevance margin personalised "
            f"{sense['margin'][0]:.3f}, not {sense['margin'][1]:.3f}, diff "
            f"{sense['margin'][2]:+.3f} +- {sense['margin'][3]:.3f}"
        )
    clean = {
        k: None if isinstance(v, float) and not math.isfinite(v) else v for k, v in summary.items()
    }
    print(json.dumps(clean, sort_keys=True), flush=True)


if __name__ == "__main__":
    sys.exit(main())
