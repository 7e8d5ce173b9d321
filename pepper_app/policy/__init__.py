"""Policies that choose what the robot says: the rule-based baseline and the GPT PPO policy.

Knows nothing of trees, robots or the simulator.
"""

from pepper_app.core.dialogue import DialogueTurn, PolicyContext, PolicyResponse
from pepper_app.policy.base import Policy

__all__ = ["DialogueTurn", "Policy", "PolicyContext", "PolicyResponse"]
