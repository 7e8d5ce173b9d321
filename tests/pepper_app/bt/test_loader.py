"""The shipped trees load; every kind of tree mistake is a TreeError naming file, line, node."""

from __future__ import annotations

import json
import re
from pathlib import Path

import py_trees
import pytest

from behaviours.registry import REGISTRY
from pepper_app.bt.loader import TreeError, load_tree
from pepper_app.cli.main import main
from pepper_app.core.errors import UsageError
from trees import TREES_DIR, find_tree, tree_names

UUID = re.compile(r"[0-9a-f]{8}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{12}")
HEADER = '<root BTCPP_format="4" main_tree_to_execute="Main">\n<BehaviorTree ID="Main">\n'
FOOTER = "</BehaviorTree>\n</root>\n"


@pytest.fixture(autouse=True)
def _fresh_blackboard() -> None:
    py_trees.blackboard.Blackboard.clear()


def write(tmp_path: Path, body: str, name: str = "t.xml") -> Path:
    path = tmp_path / name
    path.write_text(HEADER + body + FOOTER, encoding="utf-8")
    return path


def expect_error(path: Path, *fragments: str) -> TreeError:
    with pytest.raises(TreeError) as info:
        load_tree(path)
    message = str(info.value)
    assert str(path) in message
    for fragment in fragments:
        assert fragment in message, message
    return info.value


@pytest.mark.parametrize("name", ["session", "baseline", "turn", "baseline_turn"])
def test_shipped_trees_load_with_stable_names(name: str) -> None:
    tree = load_tree(name)
    names = [n.name for n in tree.root.iterate()]
    assert len(names) == len(set(names))
    assert not any(UUID.search(n) for n in names), names
    again = [n.name for n in load_tree(name).root.iterate()]
    assert names == again


def test_session_tree_has_the_turn_sequence_in_order() -> None:
    tree = load_tree("session")
    leaves = [type(n).__name__ for n in tree.root.iterate() if not n.children]
    turn = leaves[leaves.index("PromptTopic") : leaves.index("EndTurn") + 1]
    assert turn == [
        "PromptTopic",
        "Listen",
        "EstimateAffect",
        "Learn",
        "Respond",
        "Express",
        "Speak",
        "EndTurn",
    ]
    assert leaves[:2] == ["WaitForPerson", "Greet"] and leaves[-1] == "Farewell"


def test_baseline_has_no_learning_and_a_rules_policy() -> None:
    nodes = list(load_tree("baseline").root.iterate())
    assert not any(type(n).__name__ == "Learn" for n in nodes)
    (respond,) = [n for n in nodes if type(n).__name__ == "Respond"]
    assert respond.policy_choice == "rules"


def test_find_tree_by_name_and_path(tmp_path: Path) -> None:
    assert find_tree("session") == TREES_DIR / "session.xml"
    assert {"session", "baseline"} <= set(tree_names())
    path = write(tmp_path, '<Greet name="hi"/>\n')
    assert find_tree(str(path)) == path.resolve()
    with pytest.raises(UsageError, match=r"unknown tree 'nope'.*session"):
        find_tree("nope")
    with pytest.raises(UsageError, match="does not exist"):
        find_tree(tmp_path / "missing.xml")


def test_malformed_xml_names_line(tmp_path: Path) -> None:
    path = write(tmp_path, '<Sequence name="s" memory="true">\n<Greet name="g">\n</Sequence>\n')
    error = expect_error(path, "malformed XML", "mismatched tag")
    assert error.line == 5


def test_unknown_tag(tmp_path: Path) -> None:
    path = write(tmp_path, '<Sequence name="s" memory="true">\n<Dance name="d"/>\n</Sequence>\n')
    error = expect_error(path, "unknown node type <Dance>", "Greet", "Sequence")
    assert error.line == 4
    assert error.node == "<Dance name='d'>"


def test_missing_required_port(tmp_path: Path) -> None:
    path = write(tmp_path, '<Speak name="speak"/>\n')
    expect_error(path, "<Speak name='speak'>", "missing input port 'response'")


def test_mistyped_constant_port(tmp_path: Path) -> None:
    path = write(tmp_path, '<Listen name="listen" timeout_s="soon"/>\n')
    expect_error(path, "parameter 'timeout_s' = 'soon'", "float")


def test_constant_for_output_port(tmp_path: Path) -> None:
    path = write(tmp_path, '<PromptTopic name="p" topic="music"/>\n')
    expect_error(path, "output port 'topic'", "expected a key like {topic}")


def test_mistyped_wiring_between_ports(tmp_path: Path) -> None:
    body = (
        '<Sequence name="s" memory="true">\n'
        '<PromptTopic name="p" topic="{x}"/>\n'
        '<Speak name="speak" response="{x}"/>\n'
        "</Sequence>\n"
    )
    expect_error(write(tmp_path, body), "'s.speak'", "PolicyResponse", "'s.p'", "str")


def test_input_nobody_writes(tmp_path: Path) -> None:
    expect_error(write(tmp_path, '<Speak name="speak" response="{said}"/>\n'), "no node writes it")


def test_malformed_key_reference(tmp_path: Path) -> None:
    path = write(tmp_path, '<Speak name="speak" response="{said"/>\n')
    expect_error(path, "malformed key")


def test_unknown_attribute(tmp_path: Path) -> None:
    path = write(tmp_path, '<Greet name="g" colour="red"/>\n')
    expect_error(path, "unknown attribute 'colour'", "gesture", "text")


def test_bad_parameter_value_from_constructor(tmp_path: Path) -> None:
    path = write(tmp_path, '<PromptTopic name="p" strategy="random" topic="{t}"/>\n')
    expect_error(path, "strategy='random'", "adaptive, sequential")


def test_parameter_cannot_be_a_key(tmp_path: Path) -> None:
    path = write(tmp_path, '<Greet name="g" text="{greeting}"/>\n')
    expect_error(path, "parameter 'text' = '{greeting}': expected a constant, not a key")


def test_unnamed_node(tmp_path: Path) -> None:
    expect_error(write(tmp_path, "<Greet/>\n"), "has no name")


def test_composite_needs_memory_and_children(tmp_path: Path) -> None:
    expect_error(write(tmp_path, '<Sequence name="s"><Greet name="g"/></Sequence>\n'), "memory=")
    expect_error(write(tmp_path, '<Sequence name="s" memory="true"/>\n'), "no children")


def test_parallel_policy_checked(tmp_path: Path) -> None:
    body = '<Parallel name="p" policy="success_on_selected"><Greet name="g"/></Parallel>\n'
    expect_error(write(tmp_path, body), "policy='success_on_selected'", "success_on_all")


def test_decorators_checked(tmp_path: Path) -> None:
    two = '<Inverter name="i"><Greet name="a"/><Greet name="b"/></Inverter>\n'
    expect_error(write(tmp_path, two), "2 children: expected exactly one")
    timeout = '<Timeout name="t" duration="2"><Greet name="a"/></Timeout>\n'
    expect_error(write(tmp_path, timeout), "wall clock")
    repeat = '<Repeat name="r" num_success="many"><Greet name="a"/></Repeat>\n'
    expect_error(write(tmp_path, repeat), "num_success", "int")
    missing = '<Repeat name="r"><Greet name="a"/></Repeat>\n'
    expect_error(write(tmp_path, missing), "missing parameter 'num_success'")


def test_subtree_id_must_exist(tmp_path: Path) -> None:
    path = write(tmp_path, '<SubTree ID="Nope" name="n"/>\n')
    expect_error(path, "ID='Nope'", "Main")


def test_missing_include(tmp_path: Path) -> None:
    path = tmp_path / "inc.xml"
    path.write_text(
        '<root BTCPP_format="4" main_tree_to_execute="Main">\n<Include file="gone.xml"/>\n'
        '<BehaviorTree ID="Main"><Greet name="g"/></BehaviorTree>\n</root>\n'
    )
    error = expect_error(path, "no such file")
    assert error.line == 2


def test_root_element_and_format(tmp_path: Path) -> None:
    path = tmp_path / "r.xml"
    path.write_text('<tree><BehaviorTree ID="Main"><Greet name="g"/></BehaviorTree></tree>')
    expect_error(path, "expected <root BTCPP_format")
    path.write_text('<root main_tree_to_execute="Main"><BehaviorTree ID="Main"/></root>')
    expect_error(path, "BTCPP_format=None")


def test_main_tree_must_exist(tmp_path: Path) -> None:
    path = tmp_path / "m.xml"
    path.write_text(
        '<root BTCPP_format="4" main_tree_to_execute="Other">'
        '<BehaviorTree ID="Main"><Greet name="g"/></BehaviorTree></root>'
    )
    expect_error(path, "main_tree_to_execute='Other'", "Main")


def test_cli_tree_show_reports_error_without_traceback(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = write(tmp_path, '<Sequence name="s" memory="true">\n<Dance name="d"/>\n</Sequence>\n')
    assert main(["tree", "show", str(path)]) == 2
    err = capsys.readouterr().err
    assert f"{path}:4" in err and "unknown node type <Dance>" in err
    assert "Traceback" not in err


def test_cli_tree_show_prints_and_writes_dot(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    dot = tmp_path / "s.dot"
    assert main(["tree", "show", "session", "--dot", str(dot), "--json"]) == 0
    out = capsys.readouterr().out
    assert "session.conversation.guarded.person_present" in out
    assert out.strip().splitlines()[-1].startswith("{")
    text = dot.read_text()
    assert text.startswith("digraph") and "farewell" in text


def test_cli_tree_leaves_lists_ports_and_parameters(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["tree", "leaves", "--json"]) == 0
    out = capsys.readouterr().out
    assert "<Listen>" in out and "vocabulary: list[str] | None = None" in out
    leaves = json.loads(out.strip().splitlines()[-1])["leaves"]
    assert set(leaves) == set(REGISTRY)
    assert leaves["Speak"]["inputs"] == ["response: PolicyResponse"]
    assert "user_text: str = '' (optional)" in leaves["EstimateAffect"]["inputs"]


def test_cli_tree_show_ports(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["tree", "show", "session", "--ports", "--json"]) == 0
    out = capsys.readouterr().out
    ports = json.loads(out.strip().splitlines()[-1])["ports"]
    turn = "session.conversation.guarded.turns.turn.steps"
    assert ports[f"{turn}.respond.response"] == "/response"
    assert ports["session.closing.closing_guarded.rate_and_learn.final_learn.response"] == (
        "/response"
    )
    assert ports[f"{turn}.listen.user_text"] == "/turn/user_text"
    assert ports[f"{turn}.learn.sam"] == "-"
