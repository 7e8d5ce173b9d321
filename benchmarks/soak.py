"""Soak: many sessions in one process (the all-day mode), with faults drawn per session.

The GPT policy with personalisation, built once and shared by every session as
in `pepper-app run --sessions`; a random persona per session (a persona keeps
its user id, so adapters grow across visits) and one random fault per session:
  - none
  - disconnect: the robot link drops and comes back within the reconnect wait
  - link_gone: the link drops for good (the session ends as robot disconnected)
  - person_leaves: the person walks out mid-conversation
  - look_away: the person is unseen for less than the grace (must resume)
  - deadline_miss: the policy deadline is 1 ms for the session (fallbacks)
  - bad_tablet: malformed tablet answers arrive during the session
Between sessions the finished session's objects are collected and the C heap's
freed pages handed back, as the lobby does (`pepper_app.session.heap`); `--keep-heap`
skips both, to see what glibc and the garbage collector keep.
`--record` gives every session its rerun recording, as `run --sessions` does.
Reports sessions, turns, faults by kind, end reasons, exceptions escaped, turns
lost (summaries vs database rows), resident memory after warm-up and at the
end, open file descriptors and threads (Python's, and the OS's) after warm-up
and at the end. Resident memory is sampled after every session: `rss_growth`
compares the two samples, `rss_growth_fit` is the least-squares line through
the samples after warm-up (its rise over those sessions over the warm-up
sample), which one noisy sample cannot swing; `--rss-csv` and `--plot` write
the samples.

    python benchmarks/soak.py --sessions 200 --warmup 50 --seed 1 --plot soak-rss.png

Prints one line per 10 sessions and a one-line JSON summary last.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import sqlite3
import tempfile
import threading
import time
import traceback
from collections import Counter
from dataclasses import replace
from pathlib import Path
from typing import Any

FAULTS = (
    "none",
    "disconnect",
    "link_gone",
    "person_leaves",
    "look_away",
    "deadline_miss",
    "bad_tablet",
)


def rss_mib() -> float:
    with open("/proc/self/status", encoding="ascii") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return float("nan")


def open_fds() -> int:
    return len(os.listdir("/proc/self/fd"))


def os_threads() -> int:
    """Every thread of the process, native ones (zenoh, rerun, torch) included."""
    return len(os.listdir("/proc/self/task"))


def fitted_growth(rss: list[float], warmup: int) -> float:
    """The rise of the least-squares line through `rss[warmup - 1:]`, over `rss[warmup - 1]`."""
    ys = rss[warmup - 1 :]
    if len(ys) < 2:
        return float("nan")
    n = len(ys)
    mean_x, mean_y = (n - 1) / 2, sum(ys) / n
    sxx = sum((x - mean_x) ** 2 for x in range(n))
    slope = sum((x - mean_x) * (y - mean_y) for x, y in enumerate(ys)) / sxx
    return slope * (n - 1) / ys[0]


def plot_rss(rss: list[float], warmup: int, path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.plot(range(1, len(rss) + 1), rss, lw=1)
    ax.axvline(warmup, color="grey", ls="--", lw=0.8, label="end of warm-up")
    ax.set_xlabel("session")
    ax.set_ylabel("resident memory (MiB)")
    ax.set_title(title, fontsize=9)
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _prepare(fault: str, rng: random.Random) -> Any:
    """An on-tick hook injecting `fault` at a random moment (None for faults set up front)."""
    from pepper_app.core.events import TabletInput
    from pepper_app.session.runtime import Runtime

    at = rng.uniform(12.0, 30.0)
    state = {"done": False}

    def hook(runtime: Runtime) -> None:
        if state["done"] or runtime.clock.now() < at:
            return
        robot: Any = runtime.robot
        if fault == "look_away" and runtime.perception.engaged:
            robot.world.hide(runtime.perception.engaged, rng.uniform(1.0, 4.0))
            state["done"] = True
        elif fault == "bad_tablet":
            for name, value in (("sam", "not-a-number"), ("", "\x00" * 50), ("sam", "99")):
                robot._emit(TabletInput(runtime.clock.now(), name, value))
            state["done"] = True

    def prepare(runtime: Runtime) -> None:
        runtime.on_tick(hook)

    return prepare if fault in ("look_away", "bad_tablet") else None


def soak(
    sessions: int,
    warmup: int,
    seed: int,
    work: Path,
    turns: int,
    keep_heap: bool = False,
    record: bool = False,
) -> tuple[dict[str, Any], list[float]]:
    from pepper_app.affect.factory import build_estimator, load_text_model
    from pepper_app.policy.factory import build_policy
    from pepper_app.session.app_config import load_config
    from pepper_app.session.assembly import NO_RECORD, LaunchOptions, _text_model, run_session
    from pepper_app.session.heap import release_session_memory
    from sim.personas import PERSONAS

    rng = random.Random(seed)
    base = load_config(None)
    base = replace(
        base,
        policy=replace(base.policy, kind="gpt", deadline_ms=10_000.0, users_dir=work / "users"),
    ).with_runtime(turns=turns, reconnect_wait_s=10.0)
    text_model = load_text_model(base.affect)
    first = build_estimator(base.affect, text_model=text_model)
    policy = build_policy(
        base.policy, seed=seed, user_id=base.runtime.user_id, text_model=_text_model(first)
    )
    db = work / "soak.sqlite"
    faults: Counter[str] = Counter()
    reasons: Counter[str] = Counter()
    escaped: list[str] = []
    summaries: list[Any] = []
    marks: dict[str, Any] = {}
    rss: list[float] = []
    started = time.perf_counter()
    for k in range(sessions):
        fault = rng.choice(FAULTS)
        faults[fault] += 1
        persona = rng.choice(sorted(PERSONAS))
        overrides: dict[str, Any] = {"seed": seed * 100_000 + k, "persona": persona}
        config = base.with_runtime(seed=(seed + k) % 2**32)
        if fault == "disconnect":
            overrides |= {"disconnect_after_s": rng.uniform(12, 30), "reconnect_after_s": 2.0}
        elif fault == "link_gone":
            overrides |= {"disconnect_after_s": rng.uniform(12, 30)}
        elif fault == "person_leaves":
            overrides |= {"leave_after_s": rng.uniform(12, 30)}
        elif fault == "deadline_miss":
            config = replace(config, policy=replace(config.policy, deadline_ms=1.0))
        recording = work / f"session-{k:03d}.rrd" if record else NO_RECORD
        options = LaunchOptions(backend="sim", robot_overrides=overrides, record=recording, db=db)
        try:
            summary = run_session(
                config,
                options,
                out=None,
                estimator=build_estimator(base.affect, text_model=text_model),
                policy=policy,
                prepare=_prepare(fault, rng),
            )
        except Exception:
            escaped.append(traceback.format_exc(limit=3))
            continue
        finally:
            if not keep_heap:
                release_session_memory()
            rss.append(rss_mib())
        summaries.append(summary)
        reasons[summary.end_reason] += 1
        if k + 1 == warmup:
            marks = {
                "rss_mib": rss_mib(),
                "fds": open_fds(),
                "threads": threading.active_count(),
                "os_threads": os_threads(),
            }
        if (k + 1) % 10 == 0:
            print(
                f"{k + 1:4d} sessions  rss {rss_mib():7.1f} MiB  fds {open_fds():3d}  "
                f"threads {threading.active_count():2d}  {time.perf_counter() - started:6.0f} s",
                flush=True,
            )
    conn = sqlite3.connect(db)
    stored = dict(conn.execute("SELECT session_id, count(*) FROM turns GROUP BY session_id"))
    integrity = conn.execute("PRAGMA integrity_check").fetchone()[0]
    conn.close()
    lost = sum(max(0, s.turns - stored.get(s.session_id, 0)) for s in summaries)
    end = {
        "rss_mib": rss_mib(),
        "fds": open_fds(),
        "threads": threading.active_count(),
        "os_threads": os_threads(),
    }
    growth = (end["rss_mib"] - marks["rss_mib"]) / marks["rss_mib"] if marks else float("nan")
    report = {
        "sessions": len(summaries),
        "turns": sum(s.turns for s in summaries),
        "faults": dict(sorted(faults.items())),
        "end_reasons": dict(sorted(reasons.items())),
        "exceptions_escaped": len(escaped),
        "first_exception": escaped[0] if escaped else None,
        "turns_lost": lost,
        "integrity": integrity,
        "warmup_sessions": warmup,
        "rss_mib_after_warmup": round(marks.get("rss_mib", float("nan")), 1),
        "rss_mib_end": round(end["rss_mib"], 1),
        "rss_growth": round(growth, 4),
        "rss_growth_fit": round(fitted_growth(rss, warmup), 4),
        "rss_mib_max_after_warmup": round(max(rss[warmup - 1 :], default=float("nan")), 1),
        "heap_released": not keep_heap,
        "recorded": record,
        "fds_after_warmup": marks.get("fds"),
        "fds_end": end["fds"],
        "threads_after_warmup": marks.get("threads"),
        "threads_end": end["threads"],
        "os_threads_after_warmup": marks.get("os_threads"),
        "os_threads_end": end["os_threads"],
        "wall_s": round(time.perf_counter() - started, 1),
        "load_average": [round(x, 2) for x in os.getloadavg()],
    }
    return report, rss


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sessions", type=int, default=200)
    parser.add_argument("--warmup", type=int, default=20)
    parser.add_argument("--turns", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--keep-heap",
        action="store_true",
        help="skip collecting and handing freed heap back between sessions",
    )
    parser.add_argument("--record", action="store_true", help="a rerun recording per session")
    parser.add_argument("--rss-csv", type=Path, help="write session,rss_mib per session here")
    parser.add_argument("--plot", type=Path, help="plot resident memory per session to this PNG")
    args = parser.parse_args()
    if not 0 < args.warmup < args.sessions:
        parser.error("--warmup must be between 0 and --sessions")
    with tempfile.TemporaryDirectory(prefix="pepper-soak-") as tmp:
        report, rss = soak(
            args.sessions,
            args.warmup,
            args.seed,
            Path(tmp),
            args.turns,
            keep_heap=args.keep_heap,
            record=args.record,
        )
    if args.rss_csv is not None:
        lines = ["session,rss_mib", *(f"{k},{v:.1f}" for k, v in enumerate(rss, 1))]
        args.rss_csv.write_text("\n".join(lines) + "\n")
    if args.plot is not None:
        title = (
            f"soak --sessions {args.sessions} --warmup {args.warmup} --seed {args.seed}"
            f"{' --keep-heap' if args.keep_heap else ''}: fitted growth "
            f"{report['rss_growth_fit']:+.1%}"
        )
        plot_rss(rss, args.warmup, args.plot, title)
    print(json.dumps(report, sort_keys=True))


if __name__ == "__main__":
    main()
