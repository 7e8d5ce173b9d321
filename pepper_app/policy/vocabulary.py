"""The conversation vocabulary shared by the trees, the simulator and the policy corpus.

Topics are what PromptTopic offers; styles are the response styles a simulated
person can prefer and the dialogue corpus is written in.
"""

from __future__ import annotations

TOPICS: tuple[str, ...] = (
    "travel",
    "food",
    "music",
    "movies",
    "sports",
    "family",
    "work",
    "pets",
    "weather",
    "books",
)

STYLES: tuple[str, ...] = ("question", "enthusiastic", "brief", "empathetic", "informative")
