"""BT.CPP compatibility: a tree written in BT.CPP's spellings loads as its py_trees
equivalent, and `tree models` writes a TreeNodesModel Groot2 can read for every leaf."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import py_trees
import pytest

from behaviours.registry import REGISTRY
from pepper_app.bt.loader import TreeError, leaf_parameters, load_tree
from pepper_app.cli.main import main
from trees import TREES_DIR

TURN = """<root BTCPP_format="4">
  <BehaviorTree ID="Turn">
    <SequenceWithMemory name="steps">
      <TurnBudget name="turn_budget"/>
      <PromptTopic name="prompt_topic" strategy="adaptive" topic="{topic}"/>
      <Listen name="listen" user_text="{user_text}"/>
      <Respond name="respond" policy="rules" topic="{topic}" user_text="{user_text}"
               response="{response}" context="{context}"/>
      <Speak name="speak" response="{response}"/>
      <EndTurn name="end_turn"/>
    </SequenceWithMemory>
  </BehaviorTree>
</root>
"""

MAIN = """<root BTCPP_format="4" main_tree_to_execute="Main">
  <include path="parts/turn_btcpp.xml"/>
  <BehaviorTree ID="Main">
    <SequenceWithMemory name="session">
      <WaitForPerson name="wait" person_id="{person_id}"/>
      <ForceSuccess name="conversation">
        <ReactiveSequence name="guarded">
          <RobotConnected name="connected"/>
          <PersonPresent name="present"/>
          <Repeat name="turns" num_cycles="3">
            <SubTree ID="Turn" name="turn" response="{response}" context="{context}"/>
          </Repeat>
        </ReactiveSequence>
      </ForceSuccess>
      <ReactiveFallback name="bye_or_not">
        <Farewell name="farewell"/>
        <ForceFailure name="never"><Greet name="again"/></ForceFailure>
      </ReactiveFallback>
    </SequenceWithMemory>
  </BehaviorTree>
</root>
"""


@pytest.fixture(autouse=True)
def _fresh_blackboard() -> None:
    py_trees.blackboard.Blackboard.clear()


def _write(tmp_path: Path) -> Path:
    (tmp_path / "parts").mkdir()
    (tmp_path / "parts" / "turn_btcpp.xml").write_text(TURN, encoding="utf-8")
    main_path = tmp_path / "main.xml"
    main_path.write_text(MAIN, encoding="utf-8")
    return main_path


def _node(root: py_trees.behaviour.Behaviour, name: str) -> py_trees.behaviour.Behaviour:
    return next(n for n in root.iterate() if n.name.rsplit(".", 1)[-1] == name)


def test_a_tree_in_btcpp_spellings_loads_as_its_py_trees_equivalent(tmp_path: Path) -> None:
    tree = load_tree(_write(tmp_path))
    root = tree.root
    guarded = _node(root, "guarded")
    assert isinstance(guarded, py_trees.composites.Sequence) and guarded.memory is False
    session = _node(root, "session")
    assert isinstance(session, py_trees.composites.Sequence) and session.memory is True
    assert isinstance(_node(root, "conversation"), py_trees.decorators.FailureIsSuccess)
    assert isinstance(_node(root, "never"), py_trees.decorators.SuccessIsFailure)
    fallback = _node(root, "bye_or_not")
    assert isinstance(fallback, py_trees.composites.Selector) and fallback.memory is False
    turns = _node(root, "turns")
    assert isinstance(turns, py_trees.decorators.Repeat) and turns.num_success == 3
    leaves = [type(n).__name__ for n in root.iterate() if not n.children]
    assert leaves[leaves.index("PromptTopic") :][:3] == ["PromptTopic", "Listen", "Respond"]


def test_a_btcpp_include_of_a_missing_file_names_it(tmp_path: Path) -> None:
    path = tmp_path / "main.xml"
    path.write_text(MAIN, encoding="utf-8")
    with pytest.raises(TreeError, match=r"turn_btcpp\.xml"):
        load_tree(path)


def test_tree_models_describes_every_leaf_with_its_ports_and_parameters(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "pepper_nodes.xml"
    assert main(["tree", "models", "--out", str(out), "--json"]) == 0
    assert '"leaves":' in capsys.readouterr().out.strip().splitlines()[-1]
    model = ET.parse(out).getroot()
    assert model.tag == "root" and model.attrib["BTCPP_format"] == "4"
    nodes = {n.attrib["ID"]: n for n in model.find("TreeNodesModel") or []}
    assert set(nodes) == set(REGISTRY)
    assert nodes["PersonPresent"].tag == "Condition" and nodes["Respond"].tag == "Action"
    for tag, cls in REGISTRY.items():
        inputs = {p.attrib["name"] for p in nodes[tag].iter("input_port")}
        outputs = {p.attrib["name"] for p in nodes[tag].iter("output_port")}
        assert set(cls.input_ports()) | set(leaf_parameters(cls)) == inputs, tag
        assert set(cls.output_ports()) == outputs, tag


def test_every_attribute_of_the_shipped_trees_is_in_the_model(tmp_path: Path) -> None:
    out = tmp_path / "nodes.xml"
    assert main(["tree", "models", "--out", str(out)]) == 0
    model = ET.parse(out).getroot().find("TreeNodesModel")
    assert model is not None
    declared = {
        n.attrib["ID"]: {p.attrib["name"] for p in n if p.tag.endswith("_port")} for n in model
    }
    for path in TREES_DIR.glob("*.xml"):
        for elem in ET.parse(path).getroot().iter():
            if elem.tag in declared:
                assert set(elem.attrib) - {"name"} <= declared[elem.tag], (path.name, elem.tag)


def test_tree_models_to_an_unwritable_place_exits_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert main(["tree", "models", "--out", str(blocker / "nodes.xml")]) == 2
    assert "cannot write" in capsys.readouterr().err
