"""PromptTopic: open the turn, pick its topic, and introduce the topic when it changes.

The choice is `pepper_app.policy.topic_choice.TopicChooser`'s (adaptive for the
emotion-aware condition, sequential for the control); the leaf feeds it the
conversation so far and speaks the introduction. When the topic stays, nothing
is said: the robot's previous response already ended with a question.
"""

from typing import Any

from py_trees.common import Status
from py_trees.ports import PortInformation

from behaviours.base import ports
from behaviours.speech import SpeakingLeaf
from pepper_app.policy.topic_choice import TopicChooser, introduction


class PromptTopic(SpeakingLeaf, register=False):
    """Open the turn, choose its topic and introduce a new one; RUNNING while speaking.

    SUCCESS once the introduction is said, or at once when the topic stays.

    Args:
        name: the node's name in the tree.
        strategy, turns_per_topic, stay_above, seed: the `TopicChooser`'s settings.

    Ports:
        topic (out): the topic of this turn.
    """

    INPUT_PORTS = ports()
    OUTPUT_PORTS = ports(topic=PortInformation(str, description="the topic of this turn"))

    def __init__(
        self,
        name: str,
        strategy: str = "adaptive",
        turns_per_topic: int = 2,
        stay_above: float = 0.3,
        seed: int = 0,
        **kwargs: Any,
    ) -> None:
        super().__init__(name=name, **kwargs)
        self.chooser = TopicChooser(strategy, turns_per_topic, stay_above, seed)

    def begin(self) -> Status | None:
        conversation = self.services.conversation
        draft = conversation.begin_turn(self.now())
        last = next((t.text for t in reversed(conversation.history) if t.speaker == "user"), "")
        choice = self.chooser.next(last, conversation.topics_used, conversation.topic_rewards)
        draft.topic = choice.topic
        self._set_output("topic", choice.topic)
        if not choice.changed:
            self.feedback_message = f"turn {draft.index + 1}: staying on {choice.topic}"
            return Status.SUCCESS
        conversation.topics_used.append(choice.topic)
        said = [t.text for t in conversation.history if t.speaker == "robot"]
        self.start_speech(introduction(choice.topic, choice.requested, said))
        self.feedback_message = f"turn {draft.index + 1}: introducing {choice.topic}" + (
            " (asked for)" if choice.requested else ""
        )
        return None

    def step(self) -> Status:
        return self.speech_step()
