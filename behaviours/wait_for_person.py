"""WaitForPerson: RUNNING until someone is perceived; FAILURE if nobody comes in time.

Without a configured user id the perceived person's id becomes the user the
policy personalises for (and their learnt state is loaded).
"""

from typing import Any

from py_trees.common import Status
from py_trees.ports import PortInformation

from behaviours.base import PepperLeaf, ports
from pepper_app.core.conversation import ANONYMOUS, EndReason


class WaitForPerson(PepperLeaf, register=False):
    """RUNNING until an engaged person is perceived (SUCCESS), FAILURE after the wait.

    The wait is `[runtime] wait_for_person_s`; on FAILURE the conversation ends
    with `EndReason.NOBODY_CAME`.

    Ports:
        person_id (out): who was perceived.
    """

    INPUT_PORTS = ports()
    OUTPUT_PORTS = ports(person_id=PortInformation(str, description="who was perceived"))

    def __init__(self, name: str, **kwargs: Any) -> None:
        super().__init__(name=name, **kwargs)
        self._started = 0.0

    def begin(self) -> Status | None:
        self._started = self.now()
        return None

    def step(self) -> Status:
        perception = self.perception
        waited = self.now() - self._started
        if perception.person_present and perception.engaged is not None:
            person_id = perception.engaged
            self._set_output("person_id", person_id)
            conversation = self.services.conversation
            if conversation.user_id == ANONYMOUS:
                conversation.user_id = person_id
                self.services.worker.submit(self.services.policy.load_user, person_id)
            self.feedback_message = f"{person_id} arrived after {waited:.1f} s"
            return Status.SUCCESS
        limit = self.services.settings.wait_for_person_s
        if waited >= limit:
            self.services.conversation.end(EndReason.NOBODY_CAME)
            self.feedback_message = f"nobody came within {limit:.0f} s"
            return Status.FAILURE
        self.feedback_message = f"waiting for someone ({waited:.1f} s)"
        return Status.RUNNING
