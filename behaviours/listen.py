"""Listen: RUNNING until the person answers or the timeout; re-prompt, then move on.

After `timeout_s` without a `Heard`, the robot re-prompts (repeats its last
question) up to `reprompts` times (while `HeardPartial`s say the person is
still speaking, the wait goes on: the timeout counts from the last of them);
after that the turn goes on with an empty answer rather than stalling the
conversation. Both default to `[runtime]`
listen_timeout_s / reprompts and can be set per node in the XML, as can a
`vocabulary` ("yes;no;maybe") for word spotting; without one the robot listens
for free speech.
"""

import re
from typing import Any

from py_trees.common import Status
from py_trees.ports import PortInformation

from behaviours.base import ports
from behaviours.speech import SpeakingLeaf
from hardware.errors import RobotError
from pepper_app.core.events import Heard, HeardPartial

REPROMPT = "Sorry, I did not catch that."
_SENTENCE_END = re.compile(r"(?<=[.!?])\s+")


class Listen(SpeakingLeaf, register=False):
    """Wait for the person's answer, re-prompting on silence (module docstring).

    RUNNING while waiting; SUCCESS with the answer, or with "" once the re-prompts
    are spent.

    Args:
        name: the node's name in the tree.
        timeout_s: silence before a re-prompt (default `[runtime] listen_timeout_s`).
        reprompts: how many re-prompts (default `[runtime] reprompts`).
        min_confidence: recognitions below it are ignored.
        vocabulary: words to spot; None listens for free speech.

    Raises:
        ValueError: `timeout_s` <= 0 or `reprompts` < 0 (the tree fails to load).
    """

    INPUT_PORTS = ports()
    OUTPUT_PORTS = ports(user_text=PortInformation(str, description="what the person said"))

    def __init__(
        self,
        name: str,
        timeout_s: float | None = None,
        reprompts: int | None = None,
        min_confidence: float = 0.0,
        vocabulary: list[str] | None = None,
        **kwargs: Any,
    ) -> None:
        super().__init__(name=name, **kwargs)
        if timeout_s is not None and timeout_s <= 0:
            raise ValueError(f"timeout_s={timeout_s}: expected a number > 0")
        if reprompts is not None and reprompts < 0:
            raise ValueError(f"reprompts={reprompts}: expected an integer >= 0")
        self.timeout_s = timeout_s
        self.reprompts = reprompts
        self.min_confidence = min_confidence
        self.vocabulary = [w for w in vocabulary if w] if vocabulary else None
        self._mark = 0
        self._listen_started = 0.0
        self._turn_started = 0.0
        self._reprompts_left = 0
        self._listening = False

    @property
    def _timeout(self) -> float:
        return (
            self.timeout_s
            if self.timeout_s is not None
            else self.services.settings.listen_timeout_s
        )

    def begin(self) -> Status | None:
        settings = self.services.settings
        self._reprompts_left = self.reprompts if self.reprompts is not None else settings.reprompts
        self._turn_started = self.now()
        self._start_listening()
        return None

    def _start_listening(self) -> None:
        self._mark = self.perception.mark()
        self._listen_started = self.now()
        self.services.robot.listen(self.vocabulary)
        self._listening = True

    def step(self) -> Status:
        if self.speaking:
            if self.speech_step() == Status.RUNNING:
                return Status.RUNNING
            self._start_listening()
        heard = [
            h
            for h in self.perception.since(self._mark, Heard)
            if h.confidence >= self.min_confidence
        ]
        conversation = self.services.conversation
        draft = conversation.current(self.now())
        if heard:
            text = " ".join(h.text for h in heard).strip()
            self._stop_listening()
            self._set_output("user_text", text)
            draft.user_text = text
            draft.heard_confidence = sum(h.confidence for h in heard) / len(heard)
            draft.heard_engine = heard[-1].engine
            draft.listen_latency_s = heard[0].t - self._turn_started
            draft.extras["heard_at_s"] = heard[-1].t
            conversation.say(heard[-1].t, "user", text)
            self.feedback_message = f"heard {text!r}"
            return Status.SUCCESS
        partials = self.perception.since(self._mark, HeardPartial)
        if partials:
            self._listen_started = max(self._listen_started, partials[-1].t)
        waited = self.now() - self._listen_started
        if waited < self._timeout:
            hearing = partials[-1].text if partials else ""
            self.feedback_message = (
                f"hearing {hearing!r}"
                if hearing
                else f"listening ({waited:.1f} s of {self._timeout:.0f} s)"
            )
            return Status.RUNNING
        self._stop_listening()
        if self._reprompts_left > 0:
            self._reprompts_left -= 1
            question = _last_robot_question(conversation.history)
            self.start_speech(f"{REPROMPT} {question}".strip())
            self.feedback_message = "no answer; re-prompting"
            return Status.RUNNING
        self._set_output("user_text", "")
        draft.user_text = ""
        draft.listen_latency_s = self.now() - self._turn_started
        self.feedback_message = "no answer; moving on"
        return Status.SUCCESS

    def _stop_listening(self) -> None:
        if self._listening:
            self._listening = False
            self.services.robot.stop_listening()

    def terminate(self, new_status: Status) -> None:
        super().terminate(new_status)
        if new_status == Status.INVALID:
            try:
                self._stop_listening()
            except RobotError as exc:
                self.feedback_message = f"could not stop listening: {exc}"


def _last_robot_question(history: list[Any]) -> str:
    for turn in reversed(history):
        if turn.speaker == "robot" and turn.text != "" and not turn.text.startswith(REPROMPT):
            sentences = [s for s in _SENTENCE_END.split(turn.text.strip()) if s]
            questions = [s for s in sentences if s.endswith("?")]
            return questions[-1] if questions else sentences[-1]
    return ""
