"""`kill -9` of running sessions at seeded random moments (the CI-sized `bench_crash`), on the
simulator and on `pepper-app emulate`.

Real processes (`pepper-app run --sessions 0`, GPT policy learning per user),
real SIGKILLs, one database and one users directory across the runs; then a
clean run must load the participant's adapter and complete.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path
from types import ModuleType

BENCH = Path(__file__).resolve().parents[2] / "benchmarks" / "bench_crash.py"


def _bench() -> ModuleType:
    spec = importlib.util.spec_from_file_location("bench_crash", BENCH)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_kill_9_at_random_moments_loses_no_stored_turn_and_no_adapter(tmp_path: Path) -> None:
    report = _bench().crash_runs(runs=3, seed=11, work=tmp_path, max_delay_s=6.0)
    results = report["results"]
    assert report["integrity_failures"] == 0, results
    assert report["turns_lost"] == 0 and report["kills_ok"] == 3, results
    assert report["turns_printed"] > 0  # the kills landed mid-conversation, not before it
    assert report["adapters_broken"] == 0, results
    assert report["final_exit"] == 0, report
    assert report["final_adapter"] == "ok", report


def test_kill_9_on_the_naoqi_emulator_loses_no_stored_turn_and_the_next_run_completes(
    tmp_path: Path,
) -> None:
    report = _bench().crash_runs(runs=1, seed=3, work=tmp_path, max_delay_s=15.0, backend="naoqi")
    results = report["results"]
    assert report["integrity_failures"] == 0, results
    assert report["turns_lost"] == 0 and report["kills_ok"] == 1, results
    assert report["adapters_broken"] == 0, results
    # The clean run after the kill subscribes remote audio, talks and saves the adapter.
    assert report["final_exit"] == 0, report
    assert report["final_adapter"] == "ok", report
