"""EndTurn: close the turn; the runtime commits its record before the next turn starts."""

from py_trees.common import Status

from behaviours.base import PepperLeaf, ports


class EndTurn(PepperLeaf, register=False):
    """Close the conversation's open turn; always SUCCESS (also when no turn was open).

    Ports: none. The runtime commits the closed turn's record before the next turn
    starts, so a later leaf never sees a half-written turn.
    """

    INPUT_PORTS = ports()
    OUTPUT_PORTS = ports()

    def update(self) -> Status:
        draft = self.services.conversation.end_turn(self.now())
        if draft is None:
            self.feedback_message = "no turn was open"
            return Status.SUCCESS
        self.feedback_message = f"turn {draft.index + 1} done"
        return Status.SUCCESS
