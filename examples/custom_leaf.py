"""A leaf of your own in a tree of your own, run against the simulator.

`CountWords` reads what the person said (a declared input port, wired to the
blackboard key `{user_text}` in the XML) and asks a follow-up when the answer was
short. The tree is written next to this script and names both shipped leaves
and `CountWords`; `LaunchOptions(extra_leaves=...)` adds it to the closed
registry for this session only. (No `from __future__ import annotations` in a
leaf's module: py_trees converts XML attributes by the constructor's evaluated
annotations.)

    python examples/custom_leaf.py --turns 2
"""

import argparse
import tempfile
from pathlib import Path
from typing import Any

from py_trees.common import Status
from py_trees.ports import PortInformation

from behaviours.base import ports
from behaviours.speech import SpeakingLeaf
from pepper_app.policy.config import PolicyConfig
from pepper_app.session.app_config import AppConfig, RuntimeConfig
from pepper_app.session.assembly import NO_RECORD, LaunchOptions, run_session

TREE = """<root BTCPP_format="4" main_tree_to_execute="Main">
  <BehaviorTree ID="Main">
    <Sequence name="session" memory="true">
      <WaitForPerson name="wait_for_person" person_id="{person_id}"/>
      <Greet name="greet"/>
      <ForceSuccess name="conversation">
        <ReactiveSequence name="guarded">
          <PersonPresent name="person_present"/>
          <Repeat name="turns" num_success="-1">
            <Sequence name="turn" memory="true">
              <TurnBudget name="turn_budget"/>
              <PromptTopic name="prompt_topic" strategy="sequential" topic="{topic}"/>
              <Listen name="listen" user_text="{user_text}"/>
              <CountWords name="count_words" user_text="{user_text}" at_least="4"/>
              <Respond name="respond" policy="rules" topic="{topic}" user_text="{user_text}"
                       response="{response}" context="{context}"/>
              <Speak name="speak" response="{response}"/>
              <EndTurn name="end_turn"/>
            </Sequence>
          </Repeat>
        </ReactiveSequence>
      </ForceSuccess>
      <Farewell name="farewell"/>
    </Sequence>
  </BehaviorTree>
</root>
"""


class CountWords(SpeakingLeaf, register=False):
    """Ask for more when the person's answer had fewer than `at_least` words."""

    INPUT_PORTS = ports(user_text=PortInformation(str, description="what the person said"))
    OUTPUT_PORTS = ports()

    def __init__(self, name: str, at_least: int = 4, **kwargs: Any) -> None:
        super().__init__(name=name, **kwargs)
        self.at_least = at_least

    def begin(self) -> Status | None:
        words = len(str(self.get_input("user_text")).split())
        self.feedback_message = f"{words} words"
        if words >= self.at_least:
            return Status.SUCCESS
        self.start_speech("Could you tell me a little more?")
        return None

    def step(self) -> Status:
        return self.speech_step()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--turns", type=int, default=2)
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tree = Path(tmp) / "my_tree.xml"
        tree.write_text(TREE, encoding="utf-8")
        config = AppConfig(
            runtime=RuntimeConfig(tree=str(tree), turns=args.turns, seed=args.seed),
            policy=PolicyConfig(kind="rules"),
        )
        options = LaunchOptions(
            backend="sim",
            record=NO_RECORD,
            db=Path(tmp) / "sessions.sqlite",
            extra_leaves={"CountWords": CountWords},
        )
        summary = run_session(config, options)
    print(f"{summary.status}: {summary.turns} turns ({summary.end_reason})")
    return 0 if summary.status == "completed" else 1


if __name__ == "__main__":
    raise SystemExit(main())
