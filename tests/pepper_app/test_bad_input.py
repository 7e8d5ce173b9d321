"""Every reader of outside input turns hostile bytes into its own typed error.

The class of escape the tree loader had (an exception a parser raises on bad
bytes, reaching the user as a traceback instead of a one-line message) looked
for in the other readers of files, stdin and wire data: bytes that are not
UTF-8, JSON or TOML nested thousands deep (RecursionError), an integer past
Python's int-string digit limit (ValueError), a damaged binary file, a
directory given for a file, and JSON5 nested deep enough to crash zenoh's
parser outright. Each case here raised something else before its fix.
"""

from __future__ import annotations

import io
import json
import subprocess
import sys
import types
from pathlib import Path
from typing import Any

import pytest
import torch
from safetensors.torch import save_file
from torch import nn

from pepper_app.core.errors import ConfigError, DataError
from pepper_app.policy.lm import LMLoadError
from pepper_app.session.app_config import load_config

NOT_UTF8 = b'{"text": "caf\xe9"}\n'  # latin-1 bytes
DEEP_JSON = b"[" * 100_000
LONG_INT = b"1" * 5_000  # past the 4300-digit int-string limit


def _write(path: Path, data: bytes) -> Path:
    path.write_bytes(data)
    return path


# -- TOML: configuration, questionnaires, study files -----------------------------------


@pytest.mark.parametrize(
    ("body", "match"),
    [
        (b"[robot]\nseed = " + b"[" * 100_000, "nested too deep"),
        (b"[robot]\nseed = " + b"{a = " * 100_000, "nested too deep"),
        (b"[robot]\nseed = " + LONG_INT, "more than 4300 digits"),
    ],
    ids=["arrays", "inline-tables", "long-int"],
)
def test_config_toml_nested_or_too_long_is_a_config_error(
    tmp_path: Path, body: bytes, match: str
) -> None:
    with pytest.raises(ConfigError, match=match) as info:
        load_config(_write(tmp_path / "c.toml", body))
    assert str(tmp_path / "c.toml") in str(info.value)


def test_questionnaire_and_study_toml_nested_too_deep_are_data_errors(tmp_path: Path) -> None:
    from pepper_app.study.design import STUDY_FILE, load_study
    from pepper_app.study.participant_run import tablet_settings
    from pepper_app.study.questionnaires import load_file

    deep = b"a = " + b"[" * 100_000
    with pytest.raises(DataError, match="nested too deep"):
        load_file(_write(tmp_path / "q.toml", deep))
    _write(tmp_path / STUDY_FILE, deep)
    with pytest.raises(DataError, match="nested too deep"):
        load_study(tmp_path)
    with pytest.raises(DataError, match="nested too deep"):
        tablet_settings(types.SimpleNamespace(root=tmp_path))  # only its root is read


# -- JSON and JSONL files ------------------------------------------------------------------


@pytest.mark.parametrize(
    ("data", "match"),
    [
        (b'{"topic": "pets"}\n' + NOT_UTF8, r"line 2: byte 0xe9 is not UTF-8"),
        (DEEP_JSON, "line 1: .*nested too deep"),
        (LONG_INT, "line 1: .*a number too long"),
        (
            b'{"topic": "pets", "style": "brief", "user_emotion": "joy", "user": "u", '
            b'"robot": "r", "history": 5}',
            "history must be a list",
        ),
    ],
    ids=["not-utf8", "deep", "long-int", "history-not-a-list"],
)
def test_dialogue_corpus_bad_bytes_are_data_errors(tmp_path: Path, data: bytes, match: str) -> None:
    from pepper_app.policy.corpus import load_corpus

    with pytest.raises(DataError, match=match):
        load_corpus(_write(tmp_path / "c.jsonl", data))


def _checkpoint(directory: Path) -> Path:
    """A minimal checkpoint `read_checkpoint` accepts: metadata, policy dir, state at step 2."""
    from pepper_app.policy.checkpoint import CHECKPOINT_VERSION, META_FILE, POLICY_DIR, STATE_FILE

    directory.mkdir()
    (directory / POLICY_DIR).mkdir()
    (directory / META_FILE).write_text(json.dumps({"version": CHECKPOINT_VERSION, "step": 2}))
    torch.save({"global_step": 2}, directory / STATE_FILE)
    return directory


def test_a_minimal_checkpoint_reads(tmp_path: Path) -> None:
    from pepper_app.policy.checkpoint import read_checkpoint

    assert read_checkpoint(_checkpoint(tmp_path / "run")).step == 2


@pytest.mark.parametrize(
    ("name", "data", "match"),
    [
        ("meta", NOT_UTF8, "unreadable checkpoint metadata .*utf-8"),
        ("meta", DEEP_JSON, r"unreadable checkpoint metadata \(nested too deep\)"),
        ("state", b"not a pickle at all", "unreadable trainer state"),
        ("state", None, "trainer state is a list"),
        ("state", b"", "unreadable trainer state"),
    ],
    ids=["meta-not-utf8", "meta-deep", "state-garbage", "state-not-a-dict", "state-empty"],
)
def test_damaged_checkpoint_files_are_data_errors(
    tmp_path: Path, name: str, data: bytes | None, match: str
) -> None:
    from pepper_app.policy.checkpoint import META_FILE, STATE_FILE, read_checkpoint

    run = _checkpoint(tmp_path / "run")
    target = run / (META_FILE if name == "meta" else STATE_FILE)
    if data is None:
        torch.save([1, 2], target)
    else:
        target.write_bytes(data)
    with pytest.raises(DataError, match=match):
        read_checkpoint(run)


class _TinyLM(nn.Module):
    """What `LMRewardModel.load` needs of an LM: a hidden size and a device."""

    def __init__(self, hidden: int) -> None:
        super().__init__()
        self.config = types.SimpleNamespace(hidden_size=hidden)
        self.proj = nn.Linear(1, 1)


def _reward_dir(directory: Path, meta: bytes, head: bytes | None = None) -> Path:
    from pepper_app.policy.reward import HEAD_FILE, META_FILE, RewardHead

    directory.mkdir()
    (directory / META_FILE).write_bytes(meta)
    if head is None:
        save_file(RewardHead(8).state_dict(), str(directory / HEAD_FILE))
    else:
        (directory / HEAD_FILE).write_bytes(head)
    return directory


def test_a_saved_reward_head_loads(tmp_path: Path) -> None:
    from pepper_app.policy.reward import LMRewardModel

    path = _reward_dir(tmp_path / "r", json.dumps({"hidden_size": 8, "max_tokens": 32}).encode())
    assert LMRewardModel.load(path, _TinyLM(8), None).max_tokens == 32


@pytest.mark.parametrize(
    ("meta", "head", "match"),
    [
        (b"{nope", None, "unreadable reward-head metadata"),
        (NOT_UTF8, None, "unreadable reward-head metadata .*utf-8"),
        (DEEP_JSON, None, r"unreadable reward-head metadata \(nested too deep\)"),
        (b"[8]", None, "a JSON list: expected an object"),
        (b'{"hidden_size": 8, "max_tokens": "many"}', None, "max_tokens = 'many'"),
        (b'{"hidden_size": 8}', b"\x00" * 20, "cannot load the reward head"),
    ],
    ids=["bad-json", "not-utf8", "deep", "not-an-object", "max-tokens", "damaged-weights"],
)
def test_damaged_reward_head_files_are_data_errors(
    tmp_path: Path, meta: bytes, head: bytes | None, match: str
) -> None:
    from pepper_app.policy.reward import LMRewardModel

    with pytest.raises(DataError, match=match):
        LMRewardModel.load(_reward_dir(tmp_path / "r", meta, head), _TinyLM(8), None)


@pytest.mark.parametrize("data", [NOT_UTF8, DEEP_JSON], ids=["not-utf8", "deep"])
def test_lm_directory_config_json_bad_bytes_are_lm_load_errors(tmp_path: Path, data: bytes) -> None:
    from pepper_app.policy.lm import _check_directory

    _write(tmp_path / "config.json", data)
    with pytest.raises(LMLoadError, match=r"config\.json is not valid JSON"):
        _check_directory(tmp_path)


@pytest.mark.parametrize("data", [NOT_UTF8, DEEP_JSON], ids=["not-utf8", "deep"])
def test_text_affect_model_config_bad_bytes_are_data_errors(tmp_path: Path, data: bytes) -> None:
    from pepper_app.affect.text import HeadConfig

    with pytest.raises(DataError, match="unreadable model config"):
        HeadConfig.read(_write(tmp_path / "config.json", data))


def test_decision_fusion_trust_nested_too_deep_is_a_data_error(tmp_path: Path) -> None:
    from pepper_app.affect.fusion import DecisionFusion

    _write(tmp_path / "decision.json", DEEP_JSON)
    with pytest.raises(DataError, match="decision-level trust"):
        DecisionFusion.load(tmp_path)


# -- JSON5 for zenoh: the router config and the access-control file ----------------------


def _json5_reader(name: str) -> Any:
    from pepper_app.serve.acl import read_acl
    from pepper_app.serve.router import router_config

    return read_acl if name == "acl" else router_config


@pytest.mark.parametrize("reader", ["acl", "router"])
def test_json5_file_not_utf8_is_a_config_error(tmp_path: Path, reader: str) -> None:
    path = _write(tmp_path / "f.json5", b'{"enabled": "caf\xe9"}')
    with pytest.raises(ConfigError, match="line 1: byte 0xe9 is not UTF-8") as info:
        _json5_reader(reader)(path)
    assert str(path) in str(info.value) and "\n" not in str(info.value)


def test_json5_file_nested_too_deep_is_a_config_error_not_a_crash(tmp_path: Path) -> None:
    """In a child process: before the fix, zenoh's parser overflowed its stack on this
    file and the process died of SIGSEGV, which would take the test session with it."""
    path = _write(tmp_path / "f.json5", b"{a: " + b"[" * 100_000)
    code = (
        "import sys\nfrom pathlib import Path\n"
        "from pepper_app.core.errors import ConfigError\n"
        "from pepper_app.serve.acl import read_acl\n"
        "from pepper_app.serve.router import router_config\n"
        "for reader in (read_acl, router_config):\n"
        "    try:\n"
        f"        reader(Path({str(path)!r}))\n"
        "    except ConfigError as exc:\n"
        "        print(exc)\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=False
    )
    assert done.returncode == 0, (done.returncode, done.stderr[-2000:])
    lines = done.stdout.splitlines()
    assert len(lines) == 2, done.stdout
    assert all(str(path) in line and "at most 64 deep" in line for line in lines), lines


def test_json5_nesting_ignores_brackets_in_strings_and_comments() -> None:
    from pepper_app.core.tables import json5_nesting

    text = "{ // [[[[\n a: \"[[{{\", b: '{{', /* [[[[ */ c: [[1], {d: 2}] }"
    assert json5_nesting(text) == 3


# -- stdin of `policy respond` and `chat` ---------------------------------------------------


class _Reply:
    def __init__(self, text: str) -> None:
        text.encode("utf-8")  # a tokenizer rejects lone surrogates; so does this
        self.response, self.emotion, self.topic = f"you said {text}", "neutral", "pets"
        self.latency_ms, self.rejected, self.source = 1.0, [], "fake"

    def to_json(self) -> dict[str, Any]:
        return {"response": self.response}


class _Responder:
    policy = types.SimpleNamespace(name="fake")

    def __init__(self) -> None:
        self.heard: list[str] = []

    def answer(self, text: str, topic: str | None) -> _Reply:
        self.heard.append(text)
        return _Reply(text)


@pytest.fixture
def responder(monkeypatch: pytest.MonkeyPatch) -> _Responder:
    """The policy behind `policy respond` and `chat`, replaced by one that records lines."""
    from pepper_app.cli import policy_respond

    fake = _Responder()
    monkeypatch.setattr(policy_respond, "build_responder", lambda args, keep_history: fake)
    return fake


def _stdin(monkeypatch: pytest.MonkeyPatch, data: bytes, errors: str) -> None:
    monkeypatch.setattr(sys, "stdin", io.TextIOWrapper(io.BytesIO(data), "utf-8", errors))


@pytest.mark.parametrize("errors", ["strict", "surrogateescape"])
def test_policy_respond_stdin_not_utf8_exits_3_with_the_line(
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
    responder: _Responder,
    errors: str,
) -> None:
    """Under a UTF-8 locale stdin decodes strictly, under C/POSIX with surrogateescape:
    either way a non-UTF-8 byte is a DataError naming its line, not a tokenizer's
    TypeError on a lone surrogate (or a UnicodeDecodeError) from deep in the policy."""
    from pepper_app.cli.main import main

    _stdin(monkeypatch, b"hello there\nI love my caf\xe9\n", errors)
    assert main(["policy", "respond"]) == 3
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert "stdin: line 2: byte 0xe9 is not UTF-8" in err
    assert responder.heard == []


@pytest.mark.parametrize("errors", ["strict", "surrogateescape"])
def test_chat_refuses_a_line_that_is_not_utf8_and_goes_on(
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
    responder: _Responder,
    errors: str,
) -> None:
    from pepper_app.cli.chat import NOT_TEXT
    from pepper_app.cli.main import main

    _stdin(monkeypatch, b"caf\xe9\nhello\n", errors)
    assert main(["chat", "--policy", "rules"]) == 0
    out = capsys.readouterr().out
    assert NOT_TEXT in out
    assert responder.heard == ["hello"]
