"""Express: LEDs and a gesture that match the affect of what the robot is about to say.

`mode="affect"` reads the response's own affect (the estimator on its text):
hue from valence (warm for pleasant, blue for unpleasant), brightness from
arousal, and a gesture by emotion. `mode="neutral"` (the control condition)
always shows white eyes and the explaining gesture.
"""

from typing import Any

from py_trees.common import Status
from py_trees.ports import PortInformation

from behaviours.base import PepperLeaf, ports
from pepper_app.affect.base import TurnObservations
from pepper_app.core.affect_types import Affect
from pepper_app.core.dialogue import PolicyResponse

MODES = ("affect", "neutral")
GESTURE_OF: dict[str, str] = {
    "joy": "enthusiastic",
    "surprise": "enthusiastic",
    "sadness": "calm",
    "fear": "calm",
    "anger": "calm",
    "disgust": "calm",
    "neutral": "explain",
}


def colour_of(affect: Affect) -> tuple[float, float, float]:
    """RGB in [0, 1]: valence blends blue (-1) -> white (0) -> warm yellow (+1)."""
    v = max(-1.0, min(1.0, affect.valence))
    brightness = 0.55 + 0.45 * (max(-1.0, min(1.0, affect.arousal)) + 1) / 2
    rgb = (1.0, 1.0 - 0.2 * v, 1.0 - 0.8 * v) if v >= 0 else (1.0 + 0.8 * v, 1.0 + 0.5 * v, 1.0)
    return (rgb[0] * brightness, rgb[1] * brightness, rgb[2] * brightness)


class Express(PepperLeaf, register=False):
    """Set the eye LEDs and play a gesture for the response about to be said; SUCCESS.

    Args:
        name: the node's name in the tree.
        mode: "affect" (colour and gesture from the response's own affect) or
            "neutral" (white eyes and the explaining gesture, the control condition).

    Raises:
        ValueError: `mode` is not one of `MODES` (the tree fails to load).
    """

    INPUT_PORTS = ports(response=PortInformation(PolicyResponse, description="what will be said"))
    OUTPUT_PORTS = ports()

    def __init__(self, name: str, mode: str = "affect", **kwargs: Any) -> None:
        super().__init__(name=name, **kwargs)
        if mode not in MODES:
            raise ValueError(f"mode={mode!r}: expected one of {', '.join(MODES)}")
        self.mode = mode

    def begin(self) -> Status | None:
        robot = self.services.robot
        response: PolicyResponse = self.get_input("response")
        if self.mode == "neutral":
            affect = Affect.neutral(source="text", confidence=1.0)
        else:
            obs = TurnObservations(text=response.text, user_id="pepper")
            affect = self.services.estimator.estimate(obs).fused
        rgb = colour_of(affect)
        gesture = GESTURE_OF[affect.emotion] if self.mode == "affect" else "explain"
        if robot.capabilities.leds:
            robot.set_leds("FaceLeds", rgb)
        if robot.capabilities.motion:
            robot.gesture(gesture)
        self.feedback_message = (
            f"{affect.emotion}: eyes ({rgb[0]:.2f}, {rgb[1]:.2f}, {rgb[2]:.2f}), {gesture}"
        )
        return Status.SUCCESS
