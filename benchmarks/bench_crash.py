"""Crash test: `kill -9` running sessions at seeded random moments, then check what survived.

Each run starts `pepper-app run --sessions 0` on the simulator (GPT policy with
a deadline long enough that it answers and learns on a busy CPU, personalisation
on, one participant, adapters in a persistent users directory, one database
shared by all runs) and SIGKILLs it at a random moment between
model load and a few turns in. After each kill:
  - `PRAGMA integrity_check` is ok;
  - every turn whose "stored" line the process printed is in the database
    (the database may hold one more: committed, not yet printed);
  - the participant's adapter directory is whole: its metadata, weights and
    optimiser state all load (the old version or the new one, never a mix).
A last run is not killed: it must load the adapter and complete with exit 0.
With `--backend naoqi` each run talks to its own `pepper-app emulate` process.

    python benchmarks/bench_crash.py --runs 50 --seed 0
    python benchmarks/bench_crash.py --runs 50 --seed 0 --backend naoqi

Prints one line per run and a one-line JSON summary last.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import re
import signal
import sqlite3
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

STORED = re.compile(r"-- turn \d+ \(.*\) stored")
PARTICIPANT = "P-crash"
MAX_DELAY_S = {"sim": 8.0, "naoqi": 15.0}
"""Default kill window after model load: a few turns on each backend."""


def _config(work: Path) -> Path:
    path = work / "crash.toml"
    path.write_text(
        f'[policy]\nkind = "gpt"\ndeadline_ms = 10000.0\nusers_dir = "{work / "users"}"\n'
        "[runtime]\nwait_for_person_s = 30.0\n",
        encoding="utf-8",
    )
    return path


def _command(work: Path, seed: int, sessions: int, turns: int, url: str | None = None) -> list[str]:
    backend = ["--backend", "sim"] if url is None else ["--backend", "naoqi", "--url", url]
    seed_flag = ["--seed", str(seed)]
    return [
        sys.executable,
        "-m",
        "pepper_app.cli.main",
        "run",
        "--config",
        str(_config(work)),
        "--db",
        str(work / "crash.sqlite"),
        "--participant",
        PARTICIPANT,
        "--sessions",
        str(sessions),
        "--turns",
        str(turns),
        *seed_flag,
        *backend,
        "--no-record",
    ]


class Emulator:
    """`pepper-app emulate` in its own process (a fresh simulated person each start)."""

    def __init__(self, seed: int, work: Path) -> None:
        import socket

        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        self.url = f"tcp://127.0.0.1:{port}"
        # Output to a file: an unread pipe fills and blocks the emulator mid-call.
        self.log = work / f"emulate-{seed}.log"
        with self.log.open("w", encoding="utf-8") as out:
            self.proc = subprocess.Popen(
                [
                    *[sys.executable, "-m", "pepper_app.cli.main", "emulate", "--listen", self.url],
                    *["--speed", "10", "--seed", str(seed)],
                ],
                stdout=out,
                stderr=subprocess.STDOUT,
                text=True,
            )
        deadline = time.monotonic() + 120
        while "tcp://" not in self.log.read_text(encoding="utf-8", errors="replace"):
            if self.proc.poll() is not None or time.monotonic() > deadline:
                self.stop()
                raise RuntimeError("pepper-app emulate did not start: " + self.tail())
            time.sleep(0.1)

    def tail(self) -> str:
        """The last lines the emulator wrote."""
        return "".join(self.log.read_text(encoding="utf-8", errors="replace").splitlines(True)[-5:])

    def stop(self) -> None:
        # SIGTERM, not SIGINT: a job started in the background by a shell ignores
        # SIGINT, and its children inherit that.
        self.proc.send_signal(signal.SIGTERM)
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()


def _db_turns(db: Path) -> int:
    if not db.exists():
        return 0
    conn = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    try:
        return int(conn.execute("SELECT count(*) FROM turns").fetchone()[0])
    except sqlite3.Error:
        return 0
    finally:
        conn.close()


def _integrity(db: Path) -> str:
    if not db.exists():
        return "ok"
    conn = sqlite3.connect(db)
    try:
        return str(conn.execute("PRAGMA integrity_check").fetchone()[0])
    finally:
        conn.close()


def check_adapter(users: Path) -> str:
    """'none', 'ok' or what is broken about the participant's saved adapter."""
    import torch
    from safetensors.torch import load_file

    from pepper_app.core.atomic import recover_dir
    from pepper_app.policy.gpt import user_slug
    from pepper_app.policy.online import META_FILE, STATE_FILE, WEIGHTS_FILE

    path = users / user_slug(PARTICIPANT)
    recover_dir(path)
    if not path.exists():
        return "none"
    try:
        meta = json.loads((path / META_FILE).read_text())
        load_file(str(path / WEIGHTS_FILE))
        torch.load(path / STATE_FILE, weights_only=True)
    except Exception as exc:
        return f"broken: {type(exc).__name__}: {exc}"
    return "ok" if isinstance(meta, dict) else "broken: metadata is not an object"


def one_run(
    work: Path, rng: random.Random, index: int, max_delay_s: float, backend: str = "sim"
) -> dict[str, Any]:
    """Start a lobby run, SIGKILL it after a random delay past model load, check the remains."""
    started = time.monotonic()
    emulator = Emulator(seed=index, work=work) if backend == "naoqi" else None
    emulator_s = time.monotonic() - started
    try:
        result = _one_run(work, rng, index, max_delay_s, None if emulator is None else emulator.url)
        return {**result, "emulator_s": round(emulator_s, 1)}
    finally:
        if emulator is not None:
            emulator.stop()


def _one_run(
    work: Path, rng: random.Random, index: int, max_delay_s: float, url: str | None
) -> dict[str, Any]:
    db = work / "crash.sqlite"
    before = _db_turns(db)
    launched = time.monotonic()
    proc = subprocess.Popen(
        _command(work, seed=index, sessions=0, turns=3, url=url),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        cwd=work,
    )
    assert proc.stdout is not None
    printed = 0
    started = threading.Event()
    lines: list[str] = []

    def read() -> None:
        nonlocal printed
        assert proc.stdout is not None
        for line in proc.stdout:
            lines.append(line)
            if "waiting for someone" in line:
                started.set()
            if STORED.search(line):
                printed += 1

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    deadline = time.monotonic() + 300
    while not started.wait(timeout=0.2):
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            proc.wait()
            raise RuntimeError("the session never started: " + "".join(lines[-5:]))
    startup = time.monotonic() - launched
    delay = rng.random() * max_delay_s
    time.sleep(delay)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=60)
    reader.join(timeout=10)
    after = _db_turns(db)
    return {
        "run": index,
        "startup_s": round(startup, 1),
        "delay_s": round(delay, 2),
        "wall_s": round(time.monotonic() - launched, 1),
        "printed": printed,
        "stored": after - before,
        "integrity": _integrity(db),
        "adapter": check_adapter(work / "users"),
        "ok": after - before >= printed and _integrity(db) == "ok",
    }


def final_run(work: Path, backend: str = "sim") -> dict[str, Any]:
    emulator = Emulator(seed=999, work=work) if backend == "naoqi" else None
    try:
        done = subprocess.run(
            _command(
                work, seed=999, sessions=1, turns=2, url=None if emulator is None else emulator.url
            ),
            capture_output=True,
            text=True,
            cwd=work,
            timeout=600,
        )
    finally:
        if emulator is not None:
            emulator.stop()
    return {
        "exit": done.returncode,
        "adapter": check_adapter(work / "users"),
        "tail": done.stdout[-300:],
    }


def _line(r: dict[str, Any]) -> str:
    return (
        f"run {r['run']:3d}: up in {r['startup_s']:5.1f} s, killed at +{r['delay_s']:5.2f} s  "
        f"printed {r['printed']}  stored {r['stored']}  integrity {r['integrity']}  "
        f"adapter {r['adapter']}"
    )


def crash_runs(
    runs: int,
    seed: int,
    work: Path,
    max_delay_s: float = 8.0,
    backend: str = "sim",
    progress: Callable[[dict[str, Any]], None] | None = None,
) -> dict[str, Any]:
    """`runs` seeded kills then one clean run; the figures the script prints.

    `progress` is called with each run's result as it finishes.
    """
    rng = random.Random(seed)
    results = []
    for i in range(runs):
        results.append(one_run(work, rng, i, max_delay_s, backend))
        if progress is not None:
            progress(results[-1])
    last = final_run(work, backend)
    adapters = [r["adapter"] for r in results]
    return {
        "runs": runs,
        "seed": seed,
        "backend": backend,
        "kills_ok": sum(r["ok"] for r in results),
        "turns_printed": sum(r["printed"] for r in results),
        "turns_stored": sum(r["stored"] for r in results),
        "turns_lost": sum(max(0, r["printed"] - r["stored"]) for r in results),
        "integrity_failures": sum(r["integrity"] != "ok" for r in results),
        "adapters_broken": sum(a.startswith("broken") for a in adapters),
        "adapters_saved": sum(a == "ok" for a in adapters),
        "final_exit": last["exit"],
        "final_adapter": last["adapter"],
        "final_tail": last["tail"] if last["exit"] != 0 else "",
        "startup_s_mean": round(sum(r["startup_s"] for r in results) / max(1, runs), 1),
        "run_s_mean": round(sum(r["wall_s"] for r in results) / max(1, runs), 1),
        "emulator_s_mean": round(sum(r["emulator_s"] for r in results) / max(1, runs), 1),
        "results": results,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=50)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--max-delay",
        type=float,
        default=None,
        help="kill up to this many seconds after model load (default: 8 sim, 15 naoqi, "
        "whose turns take longer in wall time)",
    )
    parser.add_argument("--backend", choices=("sim", "naoqi"), default="sim")
    args = parser.parse_args()
    started = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="pepper-crash-") as tmp:
        report = crash_runs(
            args.runs,
            args.seed,
            Path(tmp),
            args.max_delay if args.max_delay is not None else MAX_DELAY_S[args.backend],
            args.backend,
            progress=lambda r: print(_line(r), flush=True),
        )
    report.pop("results")
    report["wall_s"] = round(time.perf_counter() - started, 1)
    print(json.dumps(report, sort_keys=True))


if __name__ == "__main__":
    main()
