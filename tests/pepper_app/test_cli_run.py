"""`pepper-app run` in-process and as the installed console script; bad input exits 2 cleanly."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from pepper_app.cli.main import main
from pepper_app.record.store import SessionStore


def exit_code(argv: list[str]) -> int:
    """main()'s exit status, whether it returns it or argparse exits with it."""
    try:
        return main(argv)
    except SystemExit as exc:
        return int(exc.code or 0)


SUMMARY_KEYS = {"turns", "mean_valence", "mean_reward", "record", "db", "status", "session_id"}


def test_run_streams_transcript_and_prints_json_last(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    db, record = tmp_path / "s.sqlite", tmp_path / "s.rrd"
    argv = ["run", "--turns", "2", "--seed", "1", "--persona", "empath", "--participant", "P1"]
    code = main([*argv, "--db", str(db), "--record", str(record), "--json"])
    out = capsys.readouterr().out
    assert code == 0
    lines = out.strip().splitlines()
    summary = json.loads(lines[-1])
    assert set(summary) >= SUMMARY_KEYS
    assert summary["turns"] == 2 and summary["status"] == "completed"
    assert summary["user_id"] == "P1"
    assert summary["db"] == str(db) and summary["record"] == str(record)
    assert record.stat().st_size > 0
    assert any(line.startswith("[") and "] pepper: Hello!" in line for line in lines)
    assert any("] P1: " in line for line in lines)
    assert any("affect:" in line and "reward" in line for line in lines)
    assert any(line.strip().startswith("turns: 2") and "mean valence" in line for line in lines)
    with SessionStore(db, readonly=True) as store:
        assert len(store.turns(summary["session_id"])) == 2


def test_defaults_write_under_runs(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.chdir(tmp_path)
    assert main(["run", "--turns", "1", "--tree", "baseline", "--quiet", "--json"]) == 0
    out = capsys.readouterr().out
    summary = json.loads(out.strip().splitlines()[-1])
    assert summary["db"] == "runs/sessions.sqlite"
    assert Path(summary["record"]).parent == Path("runs")
    assert Path(summary["record"]).name.startswith("baseline-enthusiast-")
    assert (tmp_path / summary["record"]).is_file() and (
        tmp_path / "runs/sessions.sqlite"
    ).is_file()
    assert "] pepper:" not in out


@pytest.mark.parametrize(
    ("argv", "fragment"),
    [
        (["--turns", "0"], "--turns: 0 must be at least 1"),
        (["--turns", "few"], "--turns: 'few' is not an integer"),
        (["--seed", "-3"], "--seed: -3 must be in"),
        (["--backend", "webots"], "invalid choice: 'webots'"),
        (["--persona", "ghost"], "'persona' = 'ghost': expected a known persona"),
        (["--backend", "naoqi", "--persona", "empath"], "--persona is for the sim backend"),
        (["--url", "tcp://10.0.0.2:9559"], "--url is for the naoqi backend"),
        (["--backend", "naoqi", "--url", "http://pepper"], "'url' = 'http://pepper'"),
        (["--record", "out.txt"], "expected a file name ending in .rrd"),
        (["--record", "a.rrd", "--no-record"], "contradict"),
        (["--lm", "gpt2", "--policy", "rules"], "cannot be combined with --policy rules"),
        (["--tree", "nope"], "unknown tree 'nope'"),
        (["--participant", " "], "'user_id' = ' '"),
        (["--config", "missing.toml"], "--config missing.toml: no such file"),
    ],
)
def test_bad_arguments_exit_2_without_traceback(
    argv: list[str], fragment: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code = exit_code(["run", "--db", str(tmp_path / "s.sqlite"), *argv])
    err = capsys.readouterr().err
    assert code == 2
    assert fragment in err, err
    assert "Traceback" not in err
    assert not (tmp_path / "s.sqlite").exists()


def test_bad_config_and_tree_files(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    config = tmp_path / "c.toml"
    config.write_text("[runtime]\nlisten_timeout_s = -1\n")
    assert main(["run", "--config", str(config)]) == 2
    err = capsys.readouterr().err
    assert f"{config}: [runtime]: field 'listen_timeout_s' = -1" in err and "Traceback" not in err
    tree = tmp_path / "t.xml"
    tree.write_text(
        '<root BTCPP_format="4"><BehaviorTree ID="T"><Speak name="s"/></BehaviorTree></root>'
    )
    assert main(["run", "--tree", str(tree), "--db", str(tmp_path / "s.sqlite")]) == 2
    err = capsys.readouterr().err
    assert f"{tree}:1: <Speak name='s'>: missing input port 'response'" in err


def test_console_script(tmp_path: Path) -> None:
    script = shutil.which("pepper-app") or str(Path(sys.executable).parent / "pepper-app")
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    result = subprocess.run(
        [
            script,
            "run",
            "--turns",
            "1",
            "--no-record",
            "--db",
            str(tmp_path / "s.sqlite"),
            "--json",
        ],
        capture_output=True,
        text=True,
        timeout=240,
        cwd=tmp_path,
        env=env,
    )
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout.strip().splitlines()[-1])
    assert summary["turns"] == 1 and summary["record"] is None
    bad = subprocess.run(
        [script, "run", "--persona", "ghost"],
        capture_output=True,
        text=True,
        timeout=240,
        cwd=tmp_path,
    )
    assert bad.returncode == 2
    assert "known persona" in bad.stderr and "Traceback" not in bad.stderr
