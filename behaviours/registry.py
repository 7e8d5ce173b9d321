"""The XML tag -> behaviour class map the tree loader uses (and nothing else).

The parser gets exactly this dict, not py_trees' global auto-registry, so a tree
can only name the leaves listed here (plus the built-in composites/decorators).
"""

from __future__ import annotations

from behaviours.base import PepperLeaf
from behaviours.end_turn import EndTurn
from behaviours.estimate_affect import EstimateAffect
from behaviours.express import Express
from behaviours.farewell import Farewell
from behaviours.greet import Greet
from behaviours.guards import LinksUp, PersonPresent, RobotConnected, TurnBudget
from behaviours.learn import Learn
from behaviours.listen import Listen
from behaviours.prompt_topic import PromptTopic
from behaviours.questionnaire import Questionnaire
from behaviours.respond import Respond
from behaviours.self_report import SelfReport
from behaviours.speak import Speak
from behaviours.wait_for_person import WaitForPerson

REGISTRY: dict[str, type[PepperLeaf]] = {
    cls.__name__: cls
    for cls in (
        WaitForPerson,
        Greet,
        PromptTopic,
        Listen,
        EstimateAffect,
        Learn,
        Respond,
        Speak,
        Express,
        SelfReport,
        Questionnaire,
        Farewell,
        EndTurn,
        PersonPresent,
        RobotConnected,
        LinksUp,
        TurnBudget,
    )
}
