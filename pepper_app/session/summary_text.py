"""The human-readable summary of a session and of a run of many (what `run` prints).

`session_text(summary)` is the few lines after one conversation (status, turns,
means, the robot's malformed input left out, a served policy's counts, the
recording and the database);
`lobby_session_line(summary)` the one line per session of a many-session run and
`lobby_text(lobby, db)` its total. Each ends with a newline.
"""

from __future__ import annotations

from pepper_app.session.lobby import LobbySummary
from pepper_app.session.runtime import SessionSummary


def _mean(value: float | None) -> str:
    return "n/a" if value is None else f"{value:+.3f}"


def session_text(summary: SessionSummary) -> str:
    """The summary lines of one session, as `pepper-app run` prints them."""
    lines = [
        f"session {summary.session_id} {summary.status} ({summary.end_reason}) after "
        f"{summary.duration_s:.1f} s session time, {summary.wall_s:.2f} s wall",
        f"  turns: {summary.turns}   mean valence: {_mean(summary.mean_valence)}"
        f"   mean reward: {_mean(summary.mean_reward)}"
        + (f"   fallbacks: {summary.fallbacks}" if summary.fallbacks else ""),
    ]
    faults = {kind: n for kind, n in summary.input_faults.items() if n}
    if faults:
        lines.append(
            "  robot input left out: "
            + ", ".join(f"{n} {kind.replace('_', ' ')}" for kind, n in sorted(faults.items()))
        )
    if summary.remote:
        r = summary.remote
        lines.append(
            f"  served policy: {r['calls']} calls, {r['failures']} failed,"
            f" lost {r['server_losses']}x; learn calls queued {r['learn_queued']},"
            f" replayed {r['learn_replayed']}, dropped {r['learn_dropped']}"
        )
    lines.append(
        f"  record: {summary.record} (open it with `rerun {summary.record}`)"
        if summary.record
        else "  record: none"
    )
    lines.append(
        f"  db: {summary.db} (pepper-app sessions show {summary.session_id} --db {summary.db})"
    )
    return "\n".join(lines) + "\n"


def lobby_session_line(summary: SessionSummary) -> str:
    """One session of a many-session run, on one line."""
    return (
        f"session {summary.session_id} {summary.status} ({summary.end_reason}): "
        f"{summary.turns} turns with {summary.user_id}, {summary.wall_s:.1f} s wall\n"
    )


def lobby_text(lobby: LobbySummary, db: str) -> str:
    """The total of a many-session run: sessions, turns, statuses, wall time, database."""
    totals = lobby.to_dict()
    return (
        f"{totals['sessions']} sessions, {totals['turns']} turns, "
        + ", ".join(f"{k} {v}" for k, v in sorted(totals["statuses"].items()))
        + f"; {lobby.wall_s:.1f} s wall; db: {db}\n"
    )
