"""EstimateAffect: fuse what was perceived of the person since the last estimate.

The window runs from the previous estimate to now, so it holds the person's
reaction to the robot's last utterance (face and body while it spoke) and their
answer (text and voice). The reward of the estimate (`affect_reward`, the
circumplex) is this turn's reward and feeds the adaptive topic choice. The
turn's record keeps how long the estimate took (`extras["affect_s"]`, real
seconds): it runs on the tick thread, between the person's words and the answer.
"""

import time
from typing import Any

from py_trees.common import Status
from py_trees.ports import PortInformation

from behaviours.base import PepperLeaf, ports
from pepper_app.affect.base import TurnObservations
from pepper_app.affect.circumplex import affect_reward
from pepper_app.core.affect_types import FusedAffect
from pepper_app.core.conversation import AffectEstimated
from pepper_app.core.events import RobotAffect
from pepper_app.core.observations import BodyObservation, FaceObservation, VoiceObservation


class EstimateAffect(PepperLeaf, register=False):
    """Fuse the engaged person's observations since the previous estimate; SUCCESS at once.

    Ports:
        user_text (in, optional): what the person said this turn (the text modality).
        affect (out): the `FusedAffect` of the window; it is also recorded on the
            conversation (`AffectEstimated`) with its circumplex reward.
    """

    INPUT_PORTS = ports(
        user_text=PortInformation(
            str, required=False, default_value="", description="what the person said"
        )
    )
    OUTPUT_PORTS = ports(affect=PortInformation(FusedAffect, description="the fused estimate"))

    def __init__(self, name: str, **kwargs: Any) -> None:
        super().__init__(name=name, **kwargs)

    def begin(self) -> Status | None:
        conversation = self.services.conversation
        perception = self.perception
        mark = conversation.affect_mark
        conversation.affect_mark = perception.mark()
        person = perception.engaged

        def mine(items: list[Any]) -> tuple[Any, ...]:
            return tuple(o for o in items if person is None or o.person_id in ("", person))

        text = str(self.get_input("user_text")).strip()
        obs = TurnObservations(
            text=text or None,
            face=mine(perception.since(mark, FaceObservation)),
            body=mine(perception.since(mark, BodyObservation)),
            voice=mine(perception.since(mark, VoiceObservation)),
            pepper=tuple(e.affect for e in mine(perception.since(mark, RobotAffect))),
            user_id=conversation.user_id,
        )
        started = time.perf_counter()
        fused = self.services.estimator.estimate(obs)
        spent = time.perf_counter() - started
        reward = affect_reward(fused.fused)
        now = self.now()
        self._set_output("affect", fused)
        draft = conversation.draft
        if draft is not None:
            draft.user_affect = fused
            draft.reward = reward
            draft.extras["affect_s"] = spent
            if draft.topic:
                conversation.topic_rewards.setdefault(draft.topic, []).append(reward)
        conversation.note(AffectEstimated(now, fused, reward))
        a = fused.fused
        used = "+".join(sorted(fused.per_modality)) or "nothing"
        self.feedback_message = (
            f"{a.emotion} v={a.valence:+.2f} a={a.arousal:+.2f} from {used} (reward {reward:+.2f})"
        )
        return Status.SUCCESS
