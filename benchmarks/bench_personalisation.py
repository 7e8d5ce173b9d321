"""Online personalisation on the simulator, with controls that can fail.

    nice python benchmarks/bench_personalisation.py --jobs 2            # held-out seeds
    nice python benchmarks/bench_personalisation.py --first-seed 0 --seeds 10 --jobs 2  # dev
    python benchmarks/bench_personalisation.py --combine a.txt b.txt   # runs made apart

Each seed is one simulated person: the persona cycles through `sim.personas`
(seed index modulo five) and the person's hidden taste (`sim.taste`) is drawn
around the persona's means from the seed. The robot never sees the taste: only
what a robot sees (the person's words, face, voice, body, the perceived affect).
Per seed, whole sessions run through the public runtime
(`pepper_app.session.assembly.run_session`, the session tree, the sim backend):

- personalised     `[policy] personalise = true`: the Learn leaf's online PPO step
                   and the user's preference model (ridge regression on the MiniLM
                   embedding of each reply; it ranks the candidates once ready).
- unpersonalised   personalise off: the global MiniLM reward model ranks.
- first sample     personalise off, one candidate: no ranking at all.
- shuffled         as personalised, but each reaction score the learner is handed
                   is the personalised session's score of another turn (that
                   session's scores, permuted): what the learner gets has the same
                   distribution and no relation to what it said. The gain over
                   unpersonalised must vanish (within +-0.03).
- swapped          the person with every preference negated (`[robot.sim] taste =
                   "opposite"`), spoken to with the personalised session's learner
                   (its adapter and preference model, frozen); against
                   `swapped base`, the same person unpersonalised, it must do worse.

The outcome is the simulated person's own valence (their state, read after every
turn, so estimator errors cannot flatter any side) averaged over the window
(turns 31-40 of 40). The robot's estimate of it is printed beside. The person's
own appraisal (dV before noise, `AppraisalTap`) of the spoken replies and of
every candidate gives the ranking's share of the gain: spoken dV = mean candidate
dV (what the generator offers, PPO's part) + chosen minus mean (the ranking's
part), so (ranking part personalised - unpersonalised) / (spoken dV personalised -
unpersonalised) is the ranking's share.

Seeds: 0-9 were used to develop the taste model, the preference model's settings
and this benchmark; the default scores seeds 1000-1019, never run before the
figures in README.md were taken. Do not tune on them.

The generator is pinned to the embedded tiny GPT (`pepper_app.policy.lm.default_lm_dir`),
whatever `[policy] lm` defaults to, so the benchmark stays fast; `--lm` picks
another. The Respond deadline and the tick's wait slice are raised to DEADLINE_MS
so a tick waits for the policy worker and every session is a function of its seed
alone (on a busy CPU the wall clock otherwise turned GPT turns into fallbacks and
charged compute as simulated decay). `--jobs` runs seeds in parallel processes.
Printed: one progress line per session, per-seed rows, the differences with 95%
t confidence intervals over seeds, figures per persona, a PNG plot (`--plot`),
and a one-line JSON summary last.
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import statistics
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, replace
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats as scipy_stats

from pepper_app.affect.config import AffectConfig
from pepper_app.core.dialogue import LearnStats, PolicyContext, PolicyResponse
from pepper_app.policy.config import PolicyConfig
from pepper_app.session.app_config import RewardConfig
from sim.human import SimHuman
from sim.personas import PERSONAS

DEADLINE_MS = 60_000.0
HELD_OUT_FIRST_SEED = 1000
DEV_SEEDS = (0, 9)
CONDITIONS = ("on", "off", "first", "shuffled", "swapped", "swapped_base")
LABELS = {
    "on": "personalised",
    "off": "unpersonalised",
    "first": "first sample",
    "shuffled": "shuffled rewards",
    "swapped": "swapped user",
    "swapped_base": "swapped base",
}
SHUFFLED_BAND = 0.03
TARGET = 0.10


def persona_of(index: int) -> str:
    """The persona of the `index`-th seed of a run: all five in turn."""
    names = sorted(PERSONAS)
    return names[index % len(names)]


@dataclass(frozen=True)
class Settings:
    turns: int
    window: tuple[int, int]
    lm: str
    candidates: int
    fusion: str
    reaction: str
    controls: bool
    control_seeds: int | None = None


def run_one(
    persona: str,
    seed: int,
    condition: str,
    settings: Settings,
    workdir: Path,
    scores_in: list[float] | None = None,
) -> dict[str, Any]:
    """One session of `condition` (module docstring); its per-turn records."""
    from pepper_app.session.app_config import AppConfig
    from pepper_app.session.assembly import NO_RECORD, LaunchOptions, run_session
    from pepper_app.session.runtime import Runtime

    personalise = condition in ("on", "shuffled", "swapped")
    candidates = 1 if condition == "first" else settings.candidates
    user_dir = workdir / f"users-{condition}"
    if condition == "swapped":  # the personalised session's learner, in a copy
        shutil.copytree(workdir / "users-on", user_dir)
    base = AppConfig()
    config = replace(
        base,
        affect=replace(base.affect, fusion=settings.fusion),
        reward=replace(base.reward, reaction=settings.reaction),
        runtime=replace(
            base.runtime,
            turns=settings.turns,
            seed=seed,
            user_id=f"{persona}-{seed}",
            max_session_s=1e5,
        ),
        policy=replace(
            base.policy,
            kind="gpt",
            lm=settings.lm,
            personalise=personalise,
            candidates=candidates,
            deadline_ms=DEADLINE_MS,
            users_dir=user_dir,
        ),
    )
    taste = "opposite" if condition.startswith("swapped") else "drawn"
    options = LaunchOptions(
        backend="sim",
        robot_overrides={"persona": persona, "seed": seed, "taste": taste},
        record=NO_RECORD,
        db=workdir / f"sessions-{condition}.sqlite",
    )
    true_valence: list[float] = []
    choices: list[dict[str, Any]] = []
    taps: list[AppraisalTap] = []
    scores: list[float] = []

    def after_tick(rt: Runtime) -> None:
        humans = getattr(rt.robot, "humans", [])
        if len(rt.turns) > len(true_valence) and humans:
            true_valence.append(statistics.fmean(h.valence for h in humans))

    def prepare(rt: Runtime) -> None:
        rt.services.settings = replace(rt.services.settings, wait_slice_s=DEADLINE_MS / 1000.0)
        rt.on_tick(after_tick)
        taps.extend(AppraisalTap(h) for h in getattr(rt.robot, "humans", []))
        policy = rt.services.policy
        respond, learn = policy.respond, policy.learn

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

        def recording_learn(ctx: PolicyContext, response: PolicyResponse, score: float) -> Any:
            scores.append(score)
            if condition == "swapped":  # frozen: A's learner as it was
                return LearnStats(updated=False, score=score)
            if condition == "shuffled" and scores_in:
                score = scores_in[(len(scores) - 1) % len(scores_in)]
            return learn(ctx, response, score)

        policy.respond = recording_respond  # type: ignore[method-assign]
        policy.learn = recording_learn  # type: ignore[method-assign]

    summary = run_session(config, options, out=None, prepare=prepare)
    from pepper_app.record.store import SessionStore

    with SessionStore(options.db) as store:  # type: ignore[arg-type]
        records = store.turns(summary.session_id)
    estimated = [
        float(r.user_affect["valence"])  # type: ignore[arg-type]
        for r in records
        if r.user_affect is not None
    ]
    heard = heard_turns([r.robot_text for r in records], taps[0].heard if taps else [])
    return {
        "turns": summary.turns,
        "fallbacks": summary.fallbacks,
        "true_valence": true_valence,
        "estimated_valence": estimated,
        "spoken": heard,
        "choices": choices,
        "scores": scores,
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


def window_parts(
    choices: list[dict[str, Any]], first: int, last: int
) -> tuple[float | None, float | None]:
    """(mean spoken dV, mean candidate dV) over the heard turns first..last (1-based)."""
    rows = [c["dvs"] for c in choices if c["dvs"] and first <= c["turn"] + 1 <= last]
    if not rows:
        return None, None
    return statistics.fmean(r[0] for r in rows), statistics.fmean(statistics.fmean(r) for r in rows)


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
    person did not hear it (they had left, it was interrupted).
    """
    out: list[Heard | None] = []
    at = 0
    for text in spoken:
        match = next((i for i in range(at, len(heard)) if heard[i].utterance == text), None)
        out.append(None if match is None else heard[match])
        at = at if match is None else match + 1
    return out


def window_mean(values: list[float], first: int, last: int) -> float | None:
    """Mean over turns first..last (1-based, inclusive); None when the session ended early."""
    window = values[first - 1 : last]
    return statistics.fmean(window) if len(window) == last - first + 1 else None


def heard_mean(turns: list[Heard | None], first: int, last: int) -> float | None:
    """Mean dV over the heard turns among first..last (1-based); None when none was heard."""
    heard = [h.dv for h in turns[first - 1 : last] if h is not None]
    return statistics.fmean(heard) if heard else None


def mean_ci(values: list[float]) -> tuple[float, float]:
    """(mean, half-width of the 95% t interval); nan half-width for fewer than two."""
    values = [v for v in values if v is not None and math.isfinite(v)]
    if not values:
        return math.nan, math.nan
    n = len(values)
    mean = statistics.fmean(values)
    if n < 2:
        return mean, math.nan
    half = scipy_stats.t.ppf(0.975, n - 1) * statistics.stdev(values) / math.sqrt(n)
    return mean, float(half)


def run_seed(settings: Settings, index_seed: tuple[int, int]) -> dict[str, Any]:
    """Every condition's session for one seed; the row of window figures."""
    index, seed = index_seed
    persona = persona_of(index)
    first, last = settings.window
    controls = settings.controls and (
        settings.control_seeds is None or index < settings.control_seeds
    )
    conditions = CONDITIONS if controls else ("on", "off", "first")
    row: dict[str, Any] = {"seed": seed, "persona": persona}
    curves: dict[str, list[float]] = {}
    with tempfile.TemporaryDirectory(prefix="bench-personalisation-") as tmp:
        on_scores: list[float] | None = None
        for k, condition in enumerate(conditions):
            start = time.perf_counter()
            scores_in = None
            if condition == "shuffled" and on_scores:
                scores_in = [float(s) for s in np.random.default_rng(seed).permutation(on_scores)]
            out = run_one(persona, seed, condition, settings, Path(tmp), scores_in)
            if condition == "on":
                on_scores = out["scores"]
            spoken_dv, cand_dv = window_parts(out["choices"], first, last)
            row[condition] = window_mean(out["true_valence"], first, last)
            row[f"{condition}_est"] = window_mean(out["estimated_valence"], first, last)
            row[f"{condition}_dv"] = spoken_dv
            row[f"{condition}_cand_dv"] = cand_dv
            gains = out["ranking_gain"]
            row[f"{condition}_gain"] = statistics.fmean(gains) if gains else None
            row[f"{condition}_fallbacks"] = out["fallbacks"]
            row[f"{condition}_turns"] = out["turns"]
            row[f"{condition}_learn_calls"] = len(out["scores"])
            curves[condition] = out["true_valence"]
            print(
                f"  seed {seed} ({persona}) {LABELS[condition]} [{k + 1}/{len(conditions)}]: "
                f"valence turns {first}-{last} {_fmt(row[condition])}, spoken dV "
                f"{_fmt(spoken_dv)}, turns {out['turns']}, fallbacks {out['fallbacks']}, "
                f"{time.perf_counter() - start:.0f} s",
                flush=True,
            )
    row["curves"] = curves
    return row


def _fmt(x: float | None) -> str:
    return "n/a" if x is None or not math.isfinite(x) else f"{x:+.3f}"


def _diff(rows: list[dict[str, Any]], a: str, b: str) -> list[float]:
    return [r[a] - r[b] for r in rows if r.get(a) is not None and r.get(b) is not None]


COMPARISONS: tuple[tuple[str, str, str], ...] = (
    ("personalised - unpersonalised", "on", "off"),
    ("personalised - first sample", "on", "first"),
    ("unpersonalised - first sample", "off", "first"),
    ("shuffled - unpersonalised", "shuffled", "off"),
    ("shuffled - first sample", "shuffled", "first"),
    ("swapped - swapped base", "swapped", "swapped_base"),
)


def summarise(rows: list[dict[str, Any]], settings: dict[str, Any], plot: Path | None) -> None:
    """Print the paired differences with 95% CIs and per persona, plot, then the JSON line."""
    first, last = settings["window"]
    rows = sorted(rows, key=lambda r: r["seed"])
    summary: dict[str, Any] = {"bench": "personalisation", **settings, "seeds": len(rows)}
    print(f"\ntrue valence over turns {first}-{last}, paired over seeds (95% t CI):")
    diffs: dict[str, Any] = {}
    for name, a, b in COMPARISONS:
        values = _diff(rows, a, b)
        if not values:
            continue
        mean, half = mean_ci(values)
        diffs[name] = {"mean": mean, "ci95": half, "n": len(values)}
        est = mean_ci(_diff(rows, f"{a}_est", f"{b}_est"))
        print(
            f"  {name:32s} {mean:+.3f} +- {half:.3f} ({len(values)} seeds; robot's estimate "
            f"{est[0]:+.3f} +- {est[1]:.3f})"
        )
    for condition in CONDITIONS:
        values = [r[condition] for r in rows if r.get(condition) is not None]
        if values:
            summary[f"{condition}_valence"] = statistics.fmean(values)
    summary["diffs"] = diffs
    # the ranking's share: spoken dV = candidates' mean dV + (chosen - mean)
    parts = [
        r
        for r in rows
        if all(r.get(k) is not None for k in ("on_dv", "off_dv", "on_cand_dv", "off_cand_dv"))
    ]
    if parts:
        spoken = mean_ci([r["on_dv"] - r["off_dv"] for r in parts])
        generator = mean_ci([r["on_cand_dv"] - r["off_cand_dv"] for r in parts])
        ranking = mean_ci(
            [(r["on_dv"] - r["on_cand_dv"]) - (r["off_dv"] - r["off_cand_dv"]) for r in parts]
        )
        # a share of a gain only where there is one
        share = ranking[0] / spoken[0] if spoken[0] > 0 else math.nan
        summary.update(
            {
                "spoken_dv_diff": spoken[0],
                "spoken_dv_diff_ci95": spoken[1],
                "generator_dv_diff": generator[0],
                "generator_dv_diff_ci95": generator[1],
                "ranking_dv_diff": ranking[0],
                "ranking_dv_diff_ci95": ranking[1],
                "ranking_share": share,
            }
        )
        print(
            f"appraisal dV of the replies spoken over turns {first}-{last}, personalised - "
            f"unpersonalised: {spoken[0]:+.4f} +- {spoken[1]:.4f} = generator (mean candidate) "
            f"{generator[0]:+.4f} +- {generator[1]:.4f} + ranking (chosen - mean) "
            f"{ranking[0]:+.4f} +- {ranking[1]:.4f}: the ranking's share "
            + (f"{share:.2f}" if math.isfinite(share) else "n/a (no gain to share)")
        )
    for key, label in (("on_gain", "preference model"), ("off_gain", "global reward model")):
        gain = mean_ci([r[key] for r in rows if r.get(key) is not None])
        summary[f"ranking_gain_{key[:-5]}"] = gain[0]
        summary[f"ranking_gain_{key[:-5]}_ci95"] = gain[1]
        print(
            f"ranking gain over a random pick among the same candidates, all ranked turns "
            f"({label}): {gain[0]:+.4f} +- {gain[1]:.4f}"
        )
    per_persona: dict[str, Any] = {}
    print("per persona (personalised - unpersonalised; shuffled - unpersonalised; swapped - base):")
    for persona in sorted({r["persona"] for r in rows}):
        mine = [r for r in rows if r["persona"] == persona]
        figures = {name: mean_ci(_diff(mine, a, b)) for name, a, b in COMPARISONS}
        per_persona[persona] = {
            name: {"mean": m, "ci95": h} for name, (m, h) in figures.items() if math.isfinite(m)
        }
        cells = "; ".join(
            f"{_fmt(figures[name][0])} +- {figures[name][1]:.3f}"
            for name in (
                "personalised - unpersonalised",
                "shuffled - unpersonalised",
                "swapped - swapped base",
            )
        )
        print(f"  {persona:11s} ({len(mine)} seeds): {cells}")
    summary["per_persona"] = per_persona
    main_diff = diffs.get("personalised - unpersonalised")
    shuffled = diffs.get("shuffled - unpersonalised")
    swapped = diffs.get("swapped - swapped base")
    summary["target_met"] = bool(
        main_diff and main_diff["mean"] >= TARGET and main_diff["mean"] - main_diff["ci95"] > 0
    )
    summary["shuffled_control_met"] = (
        None if not shuffled else bool(abs(shuffled["mean"]) <= SHUFFLED_BAND)
    )
    summary["swapped_control_met"] = None if not swapped else bool(swapped["mean"] < 0)
    print(
        f"targets: personalised - unpersonalised >= +{TARGET:.2f} with CI above 0: "
        f"{summary['target_met']}; shuffled within +-{SHUFFLED_BAND}: "
        f"{summary['shuffled_control_met']}; swapped below its base: "
        f"{summary['swapped_control_met']}"
    )
    if plot is not None and rows:
        draw(rows, settings, plot)
        summary["plot"] = str(plot)
        print(f"plot: {plot}")
    summary["per_seed"] = [{k: v for k, v in r.items() if k != "curves"} for r in rows]
    print(json.dumps(_clean(summary), sort_keys=True), flush=True)


def _clean(x: Any) -> Any:
    if isinstance(x, float):
        return None if not math.isfinite(x) else x
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_clean(v) for v in x]
    return x


def draw(rows: list[dict[str, Any]], settings: dict[str, Any], path: Path) -> None:
    """Per persona and overall: the differences with CIs; and mean valence per turn."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    first, last = settings["window"]
    personas = sorted({r["persona"] for r in rows})
    groups = [*personas, "all"]
    shown = [c for c in COMPARISONS if c[0] != "shuffled - first sample"]
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(14, 5))
    width = 0.8 / len(shown)
    for k, (name, a, b) in enumerate(shown):
        means, halves = [], []
        for g in groups:
            mine = rows if g == "all" else [r for r in rows if r["persona"] == g]
            m, h = mean_ci(_diff(mine, a, b))
            means.append(m)
            halves.append(0.0 if not math.isfinite(h) else h)
        xs = np.arange(len(groups)) + (k - (len(shown) - 1) / 2) * width
        ax.bar(xs, means, width, yerr=halves, capsize=2, label=name)
    ax.axhline(0.0, color="black", linewidth=0.8)
    ax.axhline(TARGET, color="grey", linestyle="--", linewidth=0.8)
    ax.set_xticks(
        np.arange(len(groups)),
        [
            f"{g}\n({sum(r['persona'] == g for r in rows) if g != 'all' else len(rows)})"
            for g in groups
        ],
    )
    ax.set_ylabel(f"true valence, turns {first}-{last} (difference)")
    ax.set_title("paired differences, 95% CI over seeds")
    ax.legend(fontsize=7)
    for condition in CONDITIONS:
        curves = [r["curves"][condition] for r in rows if condition in r.get("curves", {})]
        n = min((len(c) for c in curves), default=0)
        if not n:
            continue
        bx.plot(
            np.arange(1, n + 1), np.mean([c[:n] for c in curves], axis=0), label=LABELS[condition]
        )
    bx.axvspan(first, last, color="grey", alpha=0.15)
    bx.set_xlabel("turn")
    bx.set_ylabel("mean true valence")
    bx.set_title(f"{len(rows)} seeds")
    bx.legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


ROW_PREFIX = "row "
SETTINGS = ("window", "candidates", "fusion", "reaction", "lm", "controls", "turns")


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
            partial = [json.loads(x[len(ROW_PREFIX) :]) for x in lines if x.startswith(ROW_PREFIX)]
            if partial and not lines[-1].startswith("{"):  # a run still going, or cut off
                rows.extend(partial)
                continue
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
        if not rows:
            raise ValueError("--combine: no file given")
        settings = {"window": [31, 40]}  # rows of unfinished runs only: the default window
    return rows, settings


def run_seeds(args: argparse.Namespace, settings: Settings) -> list[dict[str, Any]]:
    """Each seed's `run_seed` row, in `--jobs` processes (progress printed as they finish)."""
    seeds = [(i, args.first_seed + i) for i in range(args.seeds)]
    rows: list[dict[str, Any]] = []
    start = time.perf_counter()

    def done(row: dict[str, Any]) -> None:
        rows.append(row)
        print(
            f"seed {row['seed']} ({row['persona']}) done [{len(rows)}/{len(seeds)}, "
            f"{time.perf_counter() - start:.0f} s]: personalised {_fmt(row['on'])}, "
            f"unpersonalised {_fmt(row['off'])}, first sample {_fmt(row['first'])}"
            + (
                f", shuffled {_fmt(row['shuffled'])}, swapped {_fmt(row['swapped'])} vs "
                f"{_fmt(row['swapped_base'])}"
                if "swapped" in row
                else ""
            ),
            flush=True,
        )
        print(ROW_PREFIX + json.dumps(_clean(row)), flush=True)  # with its valence curves

    if args.jobs > 1:
        with ProcessPoolExecutor(args.jobs, mp_context=get_context("spawn")) as pool:
            futures = [pool.submit(run_seed, settings, s) for s in seeds]
            for future in as_completed(futures):
                done(future.result())
    else:
        for s in seeds:
            done(run_seed(settings, s))
    return rows


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument(
        "--first-seed",
        type=int,
        default=HELD_OUT_FIRST_SEED,
        help=f"first seed (default {HELD_OUT_FIRST_SEED}, held out; seeds "
        f"{DEV_SEEDS[0]}-{DEV_SEEDS[1]} were used for development)",
    )
    parser.add_argument("--turns", type=int, default=40)
    parser.add_argument("--window", type=int, nargs=2, default=(31, 40), metavar=("FIRST", "LAST"))
    parser.add_argument("--jobs", type=int, default=1, help="seeds run in parallel")
    parser.add_argument(
        "--lm", default=None, help="LM directory or id (default: the embedded tiny GPT, pinned)"
    )
    default_candidates = PolicyConfig().candidates
    parser.add_argument(
        "--candidates",
        type=int,
        default=default_candidates,
        help=f"responses sampled per turn (default: [policy] candidates, {default_candidates})",
    )
    parser.add_argument(
        "--fusion",
        choices=("decision", "feature", "model"),
        default=AffectConfig().fusion,
        help="[affect] fusion for every condition (what the Learn score is read from)",
    )
    parser.add_argument(
        "--reaction",
        choices=("change", "level", "valence-change"),
        default=RewardConfig().reaction,
        help="[reward] reaction for every condition (how Learn scores a reaction)",
    )
    parser.add_argument(
        "--no-controls",
        action="store_true",
        help="run only personalised, unpersonalised and first sample (half the time)",
    )
    parser.add_argument(
        "--control-seeds",
        type=int,
        default=None,
        help="run the shuffled and swapped controls on the first K seeds only (default: all)",
    )
    parser.add_argument(
        "--plot",
        type=Path,
        default=Path("runs/bench_personalisation.png"),
        help="where the PNG plot goes (default runs/bench_personalisation.png)",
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
    if not 2 <= args.candidates <= 16:
        parser.error(f"--candidates {args.candidates}: expected an integer in 2..16")
    if args.combine:
        try:
            rows, settings = combine(args.combine)
        except ValueError as e:
            parser.error(str(e))
        print(f"combined {len(rows)} seeds from {', '.join(args.combine)}: {settings}", flush=True)
        summarise(rows, settings, args.plot)
        return 0
    from pepper_app.policy.lm import default_lm_dir

    lm = args.lm or str(default_lm_dir())
    settings_run = Settings(
        turns=args.turns,
        window=(first, last),
        lm=lm,
        candidates=args.candidates,
        fusion=args.fusion,
        reaction=args.reaction,
        controls=not args.no_controls,
        control_seeds=args.control_seeds,
    )
    held_out = args.first_seed > DEV_SEEDS[1]
    print(
        f"seeds {args.first_seed}..{args.first_seed + args.seeds - 1} "
        f"({'held out' if held_out else 'development'}), personas in turn "
        f"({', '.join(sorted(PERSONAS))}), {args.turns} turns, window {first}-{last}, "
        f"generator {lm}{' (the embedded tiny GPT, pinned)' if not args.lm else ''}, "
        f"{args.candidates} candidates, fusion {args.fusion}, reaction {args.reaction}, "
        f"conditions {', '.join(LABELS[c] for c in CONDITIONS[: 3 if args.no_controls else 6])}, "
        f"controls on {'all' if args.control_seeds is None else args.control_seeds} seeds, "
        f"Respond deadline and tick wait slice {DEADLINE_MS:.0f} ms, {args.jobs} jobs",
        flush=True,
    )
    rows = run_seeds(args, settings_run)
    settings = {
        "window": [first, last],
        "candidates": args.candidates,
        "fusion": args.fusion,
        "reaction": args.reaction,
        "lm": "embedded" if not args.lm else args.lm,
        "controls": not args.no_controls,
        "control_seeds": args.control_seeds,
        "turns": args.turns,
        "first_seed": args.first_seed,
        "held_out": held_out,
    }
    summarise(rows, settings, args.plot)
    return 0


if __name__ == "__main__":
    sys.exit(main())
