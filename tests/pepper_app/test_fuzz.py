"""Property-based fuzzing of every parser of outside input (Hypothesis).

For each parser, generated and mutated inputs give a valid result or the
parser's own typed error (a `PepperAppError` subclass), never another
exception, never a hang (each example has a deadline). Example counts are kept
moderate so the whole file runs in well under a minute on a busy CI machine;
`HYPOTHESIS_PROFILE=soak` runs ten times more, with random seeds.
"""

from __future__ import annotations

import codecs
import contextlib
import dataclasses
import io
import json
import math
import random
import shutil
import subprocess
import sys
import tomllib
import typing
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st

from hardware.naoqi import payloads
from pepper_app.affect.meld import load_meld
from pepper_app.bt.loader import TreeError, load_tree
from pepper_app.core.errors import ConfigError, DataError
from pepper_app.core.events import (
    ConnectionChanged,
    Heard,
    PersonArrived,
    RobotEvent,
    SpeechDone,
    TabletInput,
)
from pepper_app.policy.online import META_FILE, MIN_SAMPLES, STATE_FILE, WEIGHTS_FILE, OnlineLearner
from pepper_app.policy.preference import PREFERENCE_FILE, PreferenceModel
from pepper_app.session.app_config import SECTIONS, AppConfig, load_config
from pepper_app.transport import codec
from trees import TREES_DIR

# -- the bus codec ------------------------------------------------------------------

SAMPLE_EVENTS: list[RobotEvent] = [
    PersonArrived(1.0, "ann", 1.2),
    Heard(2.0, "hello there", 0.8, "ann"),
    SpeechDone(3.0, "hi", False),
    TabletInput(4.0, "button", "yes"),
    ConnectionChanged(5.0, True, "connected"),
]
FRAMES = [codec.encode(e) for e in SAMPLE_EVENTS]


def _decode_or_codec_error(data: bytes) -> None:
    try:
        event = codec.decode(data)
    except codec.CodecError:
        return
    assert codec.encode(event) == data  # what it accepts, it reproduces


@given(st.binary(max_size=300))
def test_codec_random_frames(data: bytes) -> None:
    _decode_or_codec_error(data)


@given(
    st.sampled_from(FRAMES),
    st.lists(st.tuples(st.integers(0, 400), st.integers(0, 255)), max_size=6),
    st.integers(0, 400),
    st.binary(max_size=8),
)
def test_codec_mutated_frames(
    frame: bytes, flips: list[tuple[int, int]], cut: int, tail: bytes
) -> None:
    data = bytearray(frame)
    for pos, value in flips:
        if data:
            data[pos % len(data)] = value
    _decode_or_codec_error(bytes(data[: cut if cut < len(data) else len(data)]) + tail)


# -- tree XML -----------------------------------------------------------------------

SHIPPED = sorted(p for p in TREES_DIR.glob("*.xml"))


def _mutate(root: ET.Element, rng: random.Random) -> None:
    elements = list(root.iter())
    target = rng.choice(elements)
    kind = rng.randrange(7)
    if kind == 0 and target is not root:
        parent = next(p for p in root.iter() if target in list(p))
        parent.remove(target)
    elif kind == 1:
        target.tag = rng.choice(["Sequence", "Bogus", "Greet", "Repeat", "SubTree", "x" * 50])
    elif kind == 2:
        target.append(ET.fromstring(ET.tostring(rng.choice(elements))))
    elif kind == 3 and target.attrib:
        del target.attrib[rng.choice(sorted(target.attrib))]
    elif kind == 4 and target.attrib:
        key = rng.choice(sorted(target.attrib))
        target.attrib[key + rng.choice(["", "_x"])] = rng.choice(
            ["", "-1", "abc", "{blackboard}", "1e999", "nan", "true", "{" * 3, "9" * 30]
        )
    elif kind == 5:
        target.attrib[rng.choice(["name", "ID", "memory", "num_success", "file", "wait_s"])] = (
            rng.choice(["", "x", "-3", "false", "../../etc/passwd", "turn.xml"])
        )
    else:
        deep = target
        for _ in range(rng.randrange(1, 60)):
            child = ET.SubElement(deep, rng.choice(["Sequence", "Inverter", "Selector"]))
            child.attrib["name"] = f"n{rng.randrange(1000)}"
            deep = child


def _load_or_tree_error(path: Path) -> None:
    with contextlib.suppress(TreeError):
        load_tree(path)


@given(st.sampled_from(SHIPPED), st.integers(0, 2**32 - 1), st.integers(1, 4))
def test_tree_xml_mutations(tmp_path_factory: Any, source: Path, seed: int, n: int) -> None:
    work = tmp_path_factory.mktemp("trees")
    for p in SHIPPED:
        shutil.copy(p, work / p.name)
    rng = random.Random(seed)
    tree = ET.parse(source)
    for _ in range(n):
        _mutate(tree.getroot(), rng)
    target = work / source.name
    tree.write(target, encoding="unicode")
    _load_or_tree_error(target)


@given(st.binary(max_size=400))
def test_tree_xml_random_bytes(tmp_path_factory: Any, data: bytes) -> None:
    path = tmp_path_factory.mktemp("t") / "t.xml"
    path.write_bytes(data)
    _load_or_tree_error(path)


# The XML declaration and the byte encoding of a tree file, mutated: an encoding
# name Python does not know, a codec expat cannot use, a declaration that
# contradicts the bytes or the byte-order mark, a cut through a multi-byte
# character. Each is a TreeError (or a tree), never a LookupError or ValueError.
ENCODING_NAMES = st.one_of(
    st.sampled_from(
        [
            "UTF-8",
            "utf-8",
            "utf8",
            "UTF-16",
            "utf-16-le",
            "utf-16-be",
            "UTF-32",
            "latin-1",
            "ISO-8859-1",
            "us-ascii",
            "windows-1252",
            "cp1252",
            "koi8-r",
            "mac-roman",
            "cp037",
            "utf-8-sig",
            "utf-7",
            "shift_jis",
            "euc-jp",
            "gb18030",
            "big5",
            "idna",
            "punycode",
            "rot13",
            "hex",
            "base64",
            "zlib",
            "bz2",
            "uu",
            "undefined",
            "unicode_escape",
            "raw_unicode_escape",
            "mbcs",
            "oem",
            "bogus-enc",
            "x-unknown",
            "",
            "a" * 300,
        ]
    ),
    st.from_regex(r"[A-Za-z][A-Za-z0-9._-]{0,15}", fullmatch=True),  # a well-formed EncName
)
BYTE_ENCODINGS = [
    "utf-8",
    "utf-8-sig",
    "utf-16",
    "utf-16-le",
    "utf-16-be",
    "utf-32",
    "latin-1",
    "cp1252",
    "koi8-r",
    "shift_jis",
]


@st.composite
def xml_declaration(draw: Any) -> str:
    """`<?xml ...?>` with a drawn encoding name (or none), mostly well-formed otherwise.

    One part in three is flawed (no declaration, a bad or missing version, a bad
    standalone, the parts out of order, text before it), so that most examples
    reach the encoding lookup rather than stopping at a malformed declaration.
    """
    flaw = draw(st.sampled_from([None] * 8 + ["absent", "version", "standalone", "order", "lead"]))
    if flaw == "absent":
        return ""
    quote = draw(st.sampled_from(['"', "'"]))
    if flaw == "version":
        version = draw(st.sampled_from([None, "", "x", "1"]))
    else:
        version = draw(st.sampled_from(["1.0", "1.0", "1.1", "2.0"]))
    parts = [] if version is None else [f"version={quote}{version}{quote}"]
    if draw(st.integers(0, 3)):
        parts.append(f"encoding={quote}{draw(ENCODING_NAMES)}{quote}")
    standalone = draw(
        st.sampled_from(["maybe", "", "YES"] if flaw == "standalone" else [None, "yes", "no"])
    )
    if standalone is not None:
        parts.append(f"standalone={quote}{standalone}{quote}")
    if flaw == "order":
        parts.reverse()
    lead = draw(st.sampled_from([" ", "\n", "<!-- -->"])) if flaw == "lead" else ""
    return f"{lead}<?xml {' '.join(parts)}?>\n"


def _body(source: Path, seed: int, n: int) -> str:
    """A shipped tree as text, mutated `n` times, with no XML declaration of its own."""
    rng = random.Random(seed)
    tree = ET.parse(source)
    for _ in range(n):
        _mutate(tree.getroot(), rng)
    return ET.tostring(tree.getroot(), encoding="unicode")


def _tree_bytes(body: str, declaration: str, encoding: str, bom: bool, cut: int) -> bytes:
    data = (declaration + body).encode(encoding, errors="replace")
    if bom and not data.startswith((codecs.BOM_UTF8, codecs.BOM_UTF16_LE, codecs.BOM_UTF16_BE)):
        data = codecs.BOM_UTF8 + data
    return data[: len(data) - cut] if 0 < cut < len(data) else data


@given(
    st.sampled_from(SHIPPED),
    st.integers(0, 2**32 - 1),
    st.integers(0, 2),
    xml_declaration(),
    st.sampled_from(BYTE_ENCODINGS),
    st.booleans(),
    st.integers(0, 3),
    st.lists(st.tuples(st.integers(0, 10_000), st.sampled_from([0, 0x80, 0xC3, 0xFF])), max_size=1),
)
@example(SHIPPED[0], 0, 0, '<?xml version="1.0" encoding="bogus-enc"?>\n', "utf-8", False, 0, [])
@example(SHIPPED[0], 0, 0, '<?xml version="1.0" encoding="shift_jis"?>\n', "utf-8", False, 0, [])
@example(SHIPPED[0], 0, 0, '<?xml version="1.0" encoding="latin-1"?>\n', "utf-8", True, 0, [])
@example(SHIPPED[0], 0, 0, '<?xml version="1.0" encoding="utf-16"?>\n', "utf-16", False, 1, [])
def test_tree_xml_declaration_and_byte_encoding(
    tmp_path_factory: Any,
    source: Path,
    seed: int,
    n: int,
    declaration: str,
    encoding: str,
    bom: bool,
    cut: int,
    flips: list[tuple[int, int]],
) -> None:
    work = tmp_path_factory.mktemp("trees")
    for p in SHIPPED:
        shutil.copy(p, work / p.name)
    data = bytearray(_tree_bytes(_body(source, seed, n), declaration, encoding, bom, cut))
    for pos, value in flips:
        data[pos % len(data)] = value
    target = work / source.name
    target.write_bytes(bytes(data))
    try:
        load_tree(target)
    except TreeError as exc:
        assert "\n" not in str(exc), str(exc)
        assert str(target) in str(exc)


BODY = '<root BTCPP_format="4"><BehaviorTree ID="M"><Greet name="g"/></BehaviorTree></root>'


@pytest.mark.parametrize(
    ("data", "expected"),
    [
        (f'<?xml version="1.0" encoding="bogus-enc"?>{BODY}'.encode(), "'bogus-enc'.*not a known"),
        (f'<?xml version="1.0" encoding="rot13"?>{BODY}'.encode(), "'rot13'.*not a known text"),
        (f'<?xml version="1.0" encoding="{"a" * 500}"?>{BODY}'.encode(), r"'a{40}\.\.\.'"),
        (f'<?xml version="1.0" encoding="shift_jis"?>{BODY}'.encode(), "'shift_jis'.*cannot be"),
        (f'<?xml version="1.0" encoding="utf-32"?>{BODY}'.encode(), "'utf-32'.*cannot be read"),
        (f'<?xml version="1.0" encoding="idna"?>{BODY}'.encode(), "'idna'.*cannot be read"),
        (f'<?xml version="1.0" encoding="bogus"?>{BODY}'.encode("utf-16"), "'bogus'.*not a"),
        (
            codecs.BOM_UTF8 + f'<?xml version="1.0" encoding="latin-1"?>{BODY}'.encode(),
            "byte-order mark.*'latin-1'",
        ),
        (f"<?xml version='1.0'?>\x00{BODY}".encode(), "malformed XML"),
        (f'<?xml version="1.0" encoding="utf-8"?>{BODY}'.encode()[:-1] + b"\xc3", "malformed"),
    ],
    ids=[
        "unknown",
        "not-text",
        "long-name",
        "multi-byte",
        "utf-32",
        "idna",
        "utf-16-unknown",
        "bom-mismatch",
        "nul",
        "cut-multibyte",
    ],
)
def test_tree_file_encoding_errors_are_tree_errors(
    tmp_path: Path, data: bytes, expected: str
) -> None:
    path = tmp_path / "t.xml"
    path.write_bytes(data)
    with pytest.raises(TreeError, match=expected) as info:
        load_tree(path)
    assert info.value.line == 1
    assert str(path) in str(info.value) and "\n" not in str(info.value)


@pytest.mark.parametrize(
    ("declared", "codec"),
    [
        ("UTF-8", "utf-8"),
        ("UTF-8", "utf-8-sig"),  # with a byte-order mark that agrees
        ("UTF-16", "utf-16"),
        ("UTF-16LE", "utf-16-le"),  # expat's spelling; no byte-order mark
        ("ISO-8859-1", "latin-1"),
        ("windows-1252", "cp1252"),
        ("koi8-r", "koi8-r"),
    ],
)
def test_tree_file_in_a_supported_encoding_loads(tmp_path: Path, declared: str, codec: str) -> None:
    """The refusals above leave every encoding the loader documents readable."""
    name = "привет" if codec == "koi8-r" else "café"
    text = f'<?xml version="1.0" encoding="{declared}"?>' + BODY.replace('"g"', f'"{name}"')
    path = tmp_path / "t.xml"
    path.write_bytes(text.encode(codec))
    tree = load_tree(path)
    assert [n.name for n in tree.root.iterate()] == [name]


def test_cli_tree_show_unknown_encoding_exits_2_with_one_line(tmp_path: Path) -> None:
    """`pepper-app tree show FILE`, its XML declaration naming an unknown encoding: one
    line on stderr and exit 2, as for any malformed tree, not a LookupError traceback."""
    path = tmp_path / "t.xml"
    path.write_bytes(f'<?xml version="1.0" encoding="bogus-enc"?>{BODY}'.encode())
    done = subprocess.run(
        [sys.executable, "-m", "pepper_app.cli.main", "tree", "show", str(path)],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert done.returncode == 2, done.stderr
    assert "Traceback" not in done.stderr
    lines = done.stderr.splitlines()
    assert len(lines) == 1, done.stderr
    assert lines[0].startswith(f"pepper-app tree: error: {path}:1: ")
    assert "'bogus-enc'" in lines[0] and "expected UTF-8" in lines[0]


BILLION_LAUGHS = """<?xml version="1.0"?>
<!DOCTYPE root [
 <!ENTITY a "aaaaaaaaaa">
 <!ENTITY b "&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;">
 <!ENTITY c "&b;&b;&b;&b;&b;&b;&b;&b;&b;&b;">
 <!ENTITY d "&c;&c;&c;&c;&c;&c;&c;&c;&c;&c;">
 <!ENTITY e "&d;&d;&d;&d;&d;&d;&d;&d;&d;&d;">
 <!ENTITY f "&e;&e;&e;&e;&e;&e;&e;&e;&e;&e;">
 <!ENTITY g "&f;&f;&f;&f;&f;&f;&f;&f;&f;&f;">
 <!ENTITY h "&g;&g;&g;&g;&g;&g;&g;&g;&g;&g;">
]>
<root BTCPP_format="4" main_tree_to_execute="M">
 <BehaviorTree ID="M"><Greet name="&h;"/></BehaviorTree>
</root>
"""

EXTERNAL_ENTITY = """<?xml version="1.0"?>
<!DOCTYPE root [<!ENTITY x SYSTEM "file:///etc/passwd">]>
<root BTCPP_format="4" main_tree_to_execute="M">
 <BehaviorTree ID="M"><Greet name="g" text="&x;"/></BehaviorTree>
</root>
"""

SMALL_ENTITY = """<?xml version="1.0"?>
<!DOCTYPE root [<!ENTITY who "world">]>
<root BTCPP_format="4" main_tree_to_execute="M">
 <BehaviorTree ID="M"><Greet name="g" text="hello &who;"/></BehaviorTree>
</root>
"""


@pytest.mark.parametrize(
    "text", [BILLION_LAUGHS, EXTERNAL_ENTITY, SMALL_ENTITY], ids=["laughs", "external", "small"]
)
def test_tree_xml_refuses_entity_declarations(tmp_path: Path, text: str) -> None:
    path = tmp_path / "t.xml"
    path.write_text(text)
    with pytest.raises(TreeError, match=r"DTD|DOCTYPE|entit"):
        load_tree(path)


def test_tree_xml_deep_nesting_is_a_tree_error(tmp_path: Path) -> None:
    depth = 5000
    body = '<Sequence name="s">' * depth + '<Greet name="g"/>' + "</Sequence>" * depth
    path = tmp_path / "deep.xml"
    path.write_text(
        f'<root BTCPP_format="4" main_tree_to_execute="M"><BehaviorTree ID="M">{body}'
        "</BehaviorTree></root>"
    )
    with pytest.raises(TreeError, match="deep"):
        load_tree(path)


# -- TOML configuration -------------------------------------------------------------

WRONG_VALUES = st.one_of(
    st.booleans(),
    st.integers(-(2**70), 2**70),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=20),
    st.lists(st.integers(), max_size=3),
    st.dictionaries(st.text(max_size=5), st.integers(), max_size=2),
)


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, int):
        return str(value)
    if isinstance(value, str):
        return '"' + value.encode("unicode_escape").decode("ascii").replace('"', '\\"') + '"'
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return (
        "{" + ", ".join(f"{_toml_value(str(k))} = {_toml_value(v)}" for k, v in value.items()) + "}"
    )


def _fields() -> list[tuple[str, str]]:
    hints = typing.get_type_hints(AppConfig)
    out = [("robot", name) for name in ("backend", "persona", "url", "seed", "heartbeat_s")]
    for section in SECTIONS:
        cls = hints.get(section)
        if cls is not None and dataclasses.is_dataclass(cls):
            out += [(section, f.name) for f in dataclasses.fields(cls)]
    return out


FIELDS = _fields()


@given(st.lists(st.tuples(st.sampled_from(FIELDS), WRONG_VALUES), min_size=1, max_size=4))
def test_config_wrong_types_and_ranges(
    tmp_path_factory: Any, entries: list[tuple[tuple[str, str], Any]]
) -> None:
    tables: dict[str, dict[str, Any]] = {}
    for (section, name), value in entries:
        tables.setdefault(section, {})[name] = value
    text = "".join(
        f"[{section}]\n" + "".join(f"{k} = {_toml_value(v)}\n" for k, v in table.items())
        for section, table in tables.items()
    )
    try:
        tomllib.loads(text)
    except tomllib.TOMLDecodeError:
        assume(False)
    path = tmp_path_factory.mktemp("c") / "c.toml"
    path.write_text(text, encoding="utf-8")
    try:
        config = load_config(path)
    except ConfigError as exc:
        assert "\n" not in str(exc)
        return
    assert isinstance(config, AppConfig)


@given(st.binary(max_size=300))
def test_config_random_bytes(tmp_path_factory: Any, data: bytes) -> None:
    path = tmp_path_factory.mktemp("c") / "c.toml"
    path.write_bytes(data)
    with contextlib.suppress(ConfigError):
        load_config(path)


# -- MELD CSV ------------------------------------------------------------------------

MELD_SAMPLE = (
    b"Sr No.,Utterance,Speaker,Emotion,Sentiment,Dialogue_ID,Utterance_ID,Season,Episode,"
    b"StartTime,EndTime\n"
    b'1,"Oh my God, hi!",Rachel,surprise,positive,0,0,1,1,"00:16:16,059","00:16:21,731"\n'
    b'2,I am fine.,Ross,neutral,neutral,0,1,1,1,"00:16:22,000","00:16:23,000"\n'
    b'3,That is so sad.,Monica,sadness,negative,1,0,2,3,"00:01:00,000","00:01:02,000"\n'
)


@given(
    st.lists(st.tuples(st.integers(0, 400), st.integers(0, 255)), max_size=8),
    st.integers(0, len(MELD_SAMPLE)),
)
def test_meld_csv_mutations(tmp_path_factory: Any, flips: list[tuple[int, int]], cut: int) -> None:
    data = bytearray(MELD_SAMPLE[:cut])
    for pos, value in flips:
        if data:
            data[pos % len(data)] = value
    path = tmp_path_factory.mktemp("m") / "train_sent_emo.csv"
    path.write_bytes(bytes(data))
    try:
        rows = load_meld(path)
    except DataError:
        return
    assert rows and all(r.text for r in rows)


# -- WAV recordings (`pepper-app listen transcribe --wav`) ------------------------------


def _wav(rate: int = 16000, frames: int = 64) -> bytes:
    import wave

    buf = io.BytesIO()
    with wave.open(buf, "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(rate)
        w.writeframes(bytes(2 * frames))
    return buf.getvalue()


WAV_SAMPLE = _wav()


RATE_2E9 = [(24, 0x0B), (25, 0x94), (26, 0x35), (27, 0x77), (28, 0x16), (29, 0x28), (30, 0x6B)]
RATE_2E9 += [(31, 0xEE)]  # 2,000,000,011 Hz and a byte rate that agrees with it


@given(
    st.lists(st.tuples(st.integers(12, 48), st.integers(0, 255)), min_size=1, max_size=8),
    st.integers(12, len(WAV_SAMPLE)),
)
@example([(16, 130)], len(WAV_SAMPLE))  # fmt chunk longer than the file: struct.error
@example([(17, 130)], len(WAV_SAMPLE))  # the wave module seeks past the end: RuntimeError
@example([(23, 176)], len(WAV_SAMPLE))  # 45,057 channels: ZeroDivisionError in scipy
@example([(36, 221)], len(WAV_SAMPLE))  # no data chunk: UnboundLocalError in scipy
@example([(24, 0), (25, 0), (28, 0), (29, 0)], len(WAV_SAMPLE))  # rate 0: ValueError
@example(RATE_2E9, len(WAV_SAMPLE))  # a resampler filter of 298 GiB: MemoryError
def test_wav_header_mutations(
    tmp_path_factory: Any, flips: list[tuple[int, int]], cut: int
) -> None:
    """A damaged header (bytes 12..48: fmt chunk and data chunk header) or a cut file:
    PCM at 16 kHz or a DataError, never struct.error, RuntimeError, ZeroDivisionError,
    UnboundLocalError or a resampler filter billions of taps long."""
    from pepper_app.speech.wav import read_speech_wav

    data = bytearray(WAV_SAMPLE[:cut])
    for pos, value in flips:
        if pos < len(data):
            data[pos] = value
    path = tmp_path_factory.mktemp("w") / "w.wav"
    path.write_bytes(bytes(data))
    try:
        pcm = read_speech_wav(path)
    except DataError as exc:
        assert str(path) in str(exc) and "\n" not in str(exc)
        return
    assert len(pcm) % 2 == 0


# -- per-user preference model files ---------------------------------------------------


def _embed(texts: Any) -> np.ndarray:
    return np.ones((len(texts), 16))


def _saved_preference(directory: Path) -> bytes:
    model = PreferenceModel(_embed)
    for k in range(8):
        model.observe(f"text {k}", k / 8)
    model.save(directory)
    return (directory / PREFERENCE_FILE).read_bytes()


@given(
    st.integers(0, 10_000),
    st.lists(st.tuples(st.integers(0, 10_000), st.integers(0, 7)), max_size=4),
)
def test_preference_file_truncated_and_bit_flipped(
    tmp_path_factory: Any, cut: int, flips: list[tuple[int, int]]
) -> None:
    directory = tmp_path_factory.mktemp("u")
    raw = bytearray(_saved_preference(directory))
    raw = raw[: min(cut, len(raw))] if cut < len(raw) else raw
    for pos, bit in flips:
        if raw:
            raw[pos % len(raw)] ^= 1 << bit
    (directory / PREFERENCE_FILE).write_bytes(bytes(raw))
    model = PreferenceModel(_embed)
    try:
        model.load(directory)
    except DataError:
        return
    if model.ready:
        assert len(model.predict(["hello"])) == 1


# -- per-user adapters ------------------------------------------------------------------

ADAPTER_FILES = (WEIGHTS_FILE, STATE_FILE, META_FILE)
ADAPTER_QUERY = "[topic: pets] [mood: joy]\nUser: I love my cat!\nRobot:"


@pytest.fixture(scope="module")
def adapter_learner(tiny_lm: Any, tiny_tokenizer: Any) -> Any:
    """A tiny learner with a whole adapter saved (weights, optimiser state, buffer)."""
    from pepper_app.policy.ppo import PPOConfig

    policy, reference = tiny_lm(0)
    ppo = PPOConfig.online(learning_rate=1e-3, ppo_epochs=1, seed=0)
    learner = OnlineLearner(policy, reference, tiny_tokenizer, config=ppo)
    for k in range(MIN_SAMPLES):
        learner.step(ADAPTER_QUERY, "a cat." if k % 2 else "a dog!", 0.5 - k / 8)
    return learner


@pytest.fixture(scope="module")
def saved_adapter(adapter_learner: Any, tmp_path_factory: Any) -> Path:
    directory = tmp_path_factory.mktemp("adapter")
    adapter_learner.save(directory)
    return directory


def _params(learner: Any) -> dict[str, Any]:
    return {n: p.detach().clone() for n, p in learner.model.named_parameters()}


@given(
    st.sampled_from(ADAPTER_FILES),
    st.integers(0, 1_000_000),
    st.lists(st.tuples(st.integers(0, 10**7), st.integers(0, 7)), max_size=6),
)
def test_user_adapter_truncated_and_bit_flipped(
    adapter_learner: Any,
    saved_adapter: Path,
    tmp_path_factory: Any,
    name: str,
    cut: int,
    flips: list[tuple[int, int]],
) -> None:
    import torch

    directory = tmp_path_factory.mktemp("u")
    for other in ADAPTER_FILES:
        shutil.copy(saved_adapter / other, directory / other)
    raw = bytearray((saved_adapter / name).read_bytes())
    if cut < len(raw):
        raw = raw[:cut]
    for pos, bit in flips:
        if raw:
            raw[pos % len(raw)] ^= 1 << bit
    (directory / name).write_bytes(bytes(raw))
    adapter_learner.reset()
    before = _params(adapter_learner)
    try:
        adapter_learner.load(directory)
    except DataError as exc:
        assert str(directory) in str(exc)
        after = _params(adapter_learner)
        assert all(torch.equal(before[k], after[k]) for k in before), (
            "a refused load changed the model"
        )
        return
    for p in adapter_learner.model.parameters():
        assert torch.isfinite(p).all()
    adapter_learner.step(ADAPTER_QUERY, "a cat.", 0.5)


@given(
    st.recursive(
        st.one_of(st.none(), st.booleans(), st.integers(), st.floats(), st.text(max_size=6)),
        lambda inner: st.one_of(
            st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=6), inner, max_size=4)
        ),
        max_leaves=12,
    )
)
@example({"version": 2, "mode": "full", "buffer": [["q", "r"]]})
@example({"version": 2, "mode": "full", "buffer": [["q", "r", "nan"]]})
@example({"version": 2, "mode": "full", "buffer": 5})
@example({"version": 2, "mode": "full"})
def test_user_adapter_meta_of_any_json_shape(
    adapter_learner: Any,
    saved_adapter: Path,
    tmp_path_factory: Any,
    meta: Any,
) -> None:
    directory = tmp_path_factory.mktemp("u")
    for other in ADAPTER_FILES:
        shutil.copy(saved_adapter / other, directory / other)
    (directory / META_FILE).write_text(json.dumps(meta))
    adapter_learner.reset()
    try:
        adapter_learner.load(directory)
    except DataError as exc:
        assert str(directory) in str(exc)
        assert len(adapter_learner.buffer) == 0
        return
    assert all(math.isfinite(score) for _, _, score in adapter_learner.buffer)


# -- NAOqi ALMemory payloads -------------------------------------------------------------

ANY_PAYLOAD = st.recursive(
    st.one_of(
        st.none(),
        st.booleans(),
        st.integers(-(2**40), 2**40),
        st.floats(allow_nan=True, allow_infinity=True),
        st.text(max_size=10),
        st.binary(max_size=10),
    ),
    lambda inner: st.one_of(
        st.lists(inner, max_size=6),
        st.tuples(inner, inner),
        st.dictionaries(st.text(max_size=8), inner, max_size=4),
    ),
    max_leaves=20,
)


SCALAR = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-(2**70), 2**70),
    st.text(max_size=4),
)
SHAPED_PAYLOAD = st.one_of(
    ANY_PAYLOAD,
    st.lists(SCALAR, min_size=2, max_size=3),
    st.tuples(st.text(max_size=4), SCALAR, SCALAR),
)


@pytest.mark.parametrize(
    "parse",
    [
        payloads.from_expression_properties,
        payloads.from_voice_emotion,
        payloads.from_person_state,
        payloads.attention_of,
    ],
    ids=lambda f: f.__name__,
)
@given(value=SHAPED_PAYLOAD)
def test_naoqi_payload_parsers(parse: Any, value: Any) -> None:
    with contextlib.suppress(payloads.RobotAffectError):
        parse(value)


@given(value=SHAPED_PAYLOAD)
@example(value=("ann", math.inf, 3))
@example(value=["hello", 10**400])
@example(value=math.inf)
@example(value="")
def test_naoqi_memory_event_handlers(naoqi_robot: Any, value: Any) -> None:
    """Every ALMemory event the backend subscribes to drops a malformed payload with a log
    line; nothing escapes into libqi's callback thread."""
    robot = naoqi_robot
    robot._listening = ("hello",)
    for handler in (robot._word_recognized, robot._tablet_input, robot._self_report):
        handler(value)
    tracker = robot._perception
    tracker._just_arrived(value)  # PeoplePerception/JustArrived, on libqi's thread
    for kind in ("left", "voice"):  # JustLeft, ALVoiceEmotionAnalysis: on the tracker's thread
        tracker._handle(kind, value)
    robot.poll_events()


@pytest.fixture(scope="module")
def naoqi_robot() -> Any:
    from hardware.naoqi.config import NaoqiConfig
    from hardware.naoqi.robot import NaoqiRobot
    from pepper_app.core.clock import WallClock

    return NaoqiRobot(NaoqiConfig(url="tcp://127.0.0.1:1"), WallClock())


# -- the command line ------------------------------------------------------------------


def _verb_parsers() -> list[tuple[list[str], Any]]:
    """(argv prefix, parser) for every verb and sub-verb."""
    import argparse

    from pepper_app.cli.main import build_parser

    out: list[tuple[list[str], Any]] = []

    def walk(prefix: list[str], parser: argparse.ArgumentParser) -> None:
        subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
        if prefix:
            out.append((prefix, parser))
        for sub in subs:
            for name, child in sub.choices.items():
                walk([*prefix, name], child)

    walk([], build_parser())
    return out


VERB_PARSERS = _verb_parsers()
# Not a number of any kind (a huge or negative number can be a valid value somewhere).
BAD_TEXT = st.sampled_from(["abc", "", "0x1g", "☃", "1,5", "--", "1 2", "e"])


@st.composite
def bad_argv(draw: Any) -> list[str]:
    import argparse

    prefix, parser = draw(st.sampled_from(VERB_PARSERS))
    typed = [
        a
        for a in parser._actions
        if a.option_strings and (a.type is not None or a.choices) and a.nargs in (None, "?")
    ]
    kind = draw(st.integers(0, 2 if typed else 0))
    if kind == 0:
        bad = ["--" + draw(st.text("abcdefghijklmnopqrstuvwxyz-", min_size=3, max_size=12)) + "zq"]
    else:
        action = draw(st.sampled_from(typed))
        value = draw(BAD_TEXT)
        if action.choices:
            value = "not-a-choice-" + value
        elif action.type in (str, Path) or isinstance(action.type, argparse.FileType):
            bad = ["--zz-unknown"]
            return [*prefix, *bad]
        bad = [action.option_strings[-1], value]
        if value.startswith("-"):
            bad = [f"{action.option_strings[-1]}={value}"]
    return [*prefix, *bad]


@settings(max_examples=120)
@given(argv=bad_argv())
def test_cli_bad_arguments_exit_2_with_one_line(argv: list[str]) -> None:
    from pepper_app.cli.main import main

    err = io.StringIO()
    out = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        try:
            code = main(argv)
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else 1
    text = err.getvalue()
    assert code == 2, (argv, code, text)
    assert "Traceback" not in text
    last = text.rstrip("\n").splitlines()[-1]
    assert last.startswith("pepper-app") and "error" in last, (argv, text)
