"""A simulated person's hidden taste in replies, and the simulator's own reader of it.

This is a model of a person, not a measurement of one. Each simulated individual
has preferences, in [-1, 1] (dislike .. like), over eight dimensions of what the
robot says, plus one per topic:

- length       long, elaborated replies (+) or short ones (-).
- asking       being asked back, about themselves (+), or being told things (-).
- humour       jokes, teasing, laughter.
- formality    polite, formal wording (+) or casual, chatty wording (-).
- disclosure   the robot talking about itself: its likes, its feelings, "me too".
- sympathy     being answered with sympathy ("that sounds hard", "I'm sorry").
- cheer        exuberance: gushing, "amazing", "wonderful".
- facts        being given facts: numbers, "did you know", "because".
- topics       which topics excite (+) or bore (-) them (`TOPICS`).

The persona sets the means (`sim.personas.Persona.taste`, `topic_prefs`); an
individual draws their own around them from the seed (`Taste.draw`, sd
`TASTE_SPREAD` per dimension, `TOPIC_SPREAD` per topic), so two people of one
persona differ and a learner cannot be handed one fixed rule per persona.
`Taste.opposite` is the same person with every preference negated (the benchmark's
swapped-user control).

The reader (`read`) is the simulator's own and deliberately shares nothing with
the robot's side (`pepper_app.policy`): it does not count "?" or "!" nor use the
word count the preference model once did, it imports neither
`pepper_app.policy.quality` nor `pepper_app.policy.coherence`, and it uses no
sentence encoder. It reads each dimension from word lists and patterns:

- length       word count (this module's own tokenisation): -1 at <= 2 words,
               0 at 10, +1 at >= 18, linear between.
- asking       1 when a clause asks about the listener (a clause opening with a
               wh-word followed by "you"/"your", or with an auxiliary then
               "you"/"your"; "tell me"; "what about you"), else 0.
- humour       0.7 per humour word or phrase ("funny", "joke", "haha" ...), capped at 1.
- formality    0.5 * (formal markers - casual markers - 0.5 per contraction),
               clipped to [-1, 1].
- disclosure   0.5 per first-person statement about the robot ("I like", "my
               favourite", "I feel", "me too" ...), capped at 1.
- sympathy     0.6 per sympathy phrase, capped at 1.
- cheer        0.3 per exuberant word, capped at 1.
- facts        0.4 per fact marker (a digit, "did you know", "in fact" ...), capped at 1.

The guesses, named: that these eight dimensions are where people differ (after
work on conversational style and on robot self-disclosure, but no data fitted
here), the persona means and the spreads, the linear combination of a person's
preferences with the readings (`score`), and every word list: a real person
hears far more than a lexicon can. What a person feels is expressed only through
their reactions (`sim.human`: affect, hence face, voice, body, SAM and the
emotion of their next line, and the topics they bring up); the robot never sees
a taste or a reading.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from pepper_app.policy.vocabulary import TOPICS

DIMENSIONS: tuple[str, ...] = (
    "length",
    "asking",
    "humour",
    "formality",
    "disclosure",
    "sympathy",
    "cheer",
    "facts",
)
TASTE_SPREAD = 0.45
TOPIC_SPREAD = 0.3

_WORD = re.compile(r"[a-z0-9']+")
_DIGIT = re.compile(r"\d")
_CONTRACTION = re.compile(r"[a-z]'(s|re|m|ll|ve|d|t)\b")
_CLAUSE = r"(^|[.!?,;:]\s*|\b(so|and|but|oh|well|now)\s+)"
_ASK_PATTERNS: tuple[re.Pattern[str], ...] = (
    re.compile(_CLAUSE + r"(what|how|why|where|when|which|who|whose)\b[^.!;]*\byou(r|rs|rself)?\b"),
    re.compile(
        _CLAUSE + r"(do|did|does|are|were|have|had|would|could|can|will|is|was|should|shall)"
        r"\s+(you|your)\b"
    ),
    re.compile(r"\btell me\b"),
    re.compile(r"\bwhat about you\b|\band you\b\s*[?.]?\s*$"),
)

HUMOUR: tuple[str, ...] = (
    "funny",
    "joke",
    "jokes",
    "joking",
    "kidding",
    "laugh",
    "laughing",
    "laughed",
    "haha",
    "hehe",
    "lol",
    "hilarious",
    "silly",
    "giggle",
    "amusing",
    "pun",
    "tease",
    "teasing",
    "wink",
    "goofy",
    "believe it or not",
)
FORMAL: tuple[str, ...] = (
    "certainly",
    "indeed",
    "perhaps",
    "however",
    "therefore",
    "furthermore",
    "moreover",
    "shall",
    "kindly",
    "pleasure",
    "regarding",
    "appreciate",
    "quite",
    "rather",
    "please",
    "thank you",
    "would you",
    "may i",
    "understandable",
    "i see",
    "of course",
    "fair point",
)
CASUAL: tuple[str, ...] = (
    "yeah",
    "yep",
    "nope",
    "hey",
    "gonna",
    "wanna",
    "gotta",
    "cool",
    "awesome",
    "stuff",
    "kinda",
    "sorta",
    "lol",
    "wow",
    "dude",
    "totally",
    "super",
    "okay",
    "ok",
    "oh",
    "yay",
    "yuck",
    "gross",
    "chin up",
    "haha",
    "fun",
)
DISCLOSURE: tuple[str, ...] = (
    "i like",
    "i love",
    "i enjoy",
    "i prefer",
    "i adore",
    "i hate",
    "i hated",
    "my favourite",
    "my favorite",
    "i think",
    "i feel",
    "i felt",
    "i used to",
    "i have a",
    "i had a",
    "me too",
    "i once",
    "i wish",
    "i'd love",
    "as a robot",
    "my pet",
    "my family",
    "i remember",
    "i'm a",
)
SYMPATHY: tuple[str, ...] = (
    "i'm sorry",
    "i am sorry",
    "so sorry",
    "that sounds hard",
    "sounds hard",
    "sounds tough",
    "that must",
    "must be hard",
    "must be",
    "i understand",
    "i can see why",
    "i hear you",
    "i can imagine",
    "it's okay",
    "it is okay",
    "that's okay",
    "take your time",
    "not fair",
    "upset",
    "thank you for sharing",
    "thanks for telling me",
    "i'm here",
    "makes sense",
)
CHEER: tuple[str, ...] = (
    "great",
    "wonderful",
    "amazing",
    "awesome",
    "fantastic",
    "lovely",
    "exciting",
    "brilliant",
    "fun",
    "delightful",
    "incredible",
    "wow",
    "yay",
    "perfect",
    "beautiful",
    "best",
    "marvellous",
    "terrific",
    "fabulous",
    "thrilled",
    "glad",
    "happy",
    "excellent",
    "superb",
    "magic",
    "how exciting",
    "so cool",
)
FACTS: tuple[str, ...] = (
    "did you know",
    "in fact",
    "actually",
    "because",
    "for example",
    "for instance",
    "research",
    "studies",
    "percent",
    "according to",
    "which means",
    "the reason",
    "on average",
    "typically",
    "historically",
    "the oldest",
    "the largest",
    "kilometres",
    "years",
    "million",
    "thousand",
)


def words(text: str) -> list[str]:
    """The lower-cased word tokens of `text` (this module's own tokenisation)."""
    return _WORD.findall(text.lower().replace("’", "'"))


def _hits(padded: str, phrases: tuple[str, ...]) -> int:
    """How many of `phrases` occur as whole words in `padded` (" w1 w2 ... ")."""
    return sum(padded.count(f" {p} ") for p in phrases)


def _clip(x: float, low: float = 0.0, high: float = 1.0) -> float:
    return max(low, min(high, x))


def asks_back(text: str) -> bool:
    """Whether `text` asks the listener about themselves (see the module docstring)."""
    lowered = text.lower().replace("’", "'")
    return any(p.search(lowered) for p in _ASK_PATTERNS)


def read(text: str) -> dict[str, float]:
    """The simulator's reading of each of `DIMENSIONS` off `text` (module docstring)."""
    tokens = words(text)
    padded = f" {' '.join(tokens)} "
    n = len(tokens)
    formal = _hits(padded, FORMAL)
    casual = _hits(padded, CASUAL) + 0.5 * len(_CONTRACTION.findall(" ".join(tokens)))
    facts = _hits(padded, FACTS) + (1 if _DIGIT.search(text) else 0)
    return {
        "length": _clip((n - 10) / 8, -1.0, 1.0) if n > 0 else 0.0,
        "asking": 1.0 if asks_back(text) else 0.0,
        "humour": _clip(0.7 * _hits(padded, HUMOUR)),
        "formality": _clip(0.5 * (formal - casual), -1.0, 1.0),
        "disclosure": _clip(0.5 * _hits(padded, DISCLOSURE)),
        "sympathy": _clip(0.6 * _hits(padded, SYMPATHY)),
        "cheer": _clip(0.3 * _hits(padded, CHEER)),
        "facts": _clip(0.4 * facts),
    }


@dataclass(frozen=True)
class Taste:
    """One person's preferences over `DIMENSIONS` and `TOPICS`, each in [-1, 1].

    Raises:
        ValueError: on construction, when `prefs` or `topics` do not cover exactly
            `DIMENSIONS` or `TOPICS`, or a value is outside [-1, 1].
    """

    prefs: Mapping[str, float]
    topics: Mapping[str, float] = field(default_factory=lambda: dict.fromkeys(TOPICS, 0.0))

    def __post_init__(self) -> None:
        if set(self.prefs) != set(DIMENSIONS):
            raise ValueError(f"taste prefs must cover exactly {DIMENSIONS}")
        if set(self.topics) != set(TOPICS):
            raise ValueError(f"taste topics must cover exactly {TOPICS}")
        if any(not -1.0 <= v <= 1.0 for v in [*self.prefs.values(), *self.topics.values()]):
            raise ValueError("taste values must lie in [-1, 1]")

    @classmethod
    def of(cls, means: Mapping[str, float], topics: Mapping[str, float]) -> Taste:
        """The taste at the given means (a persona's typical member)."""
        return cls(dict(means), dict(topics))

    @classmethod
    def draw(
        cls,
        means: Mapping[str, float],
        topics: Mapping[str, float],
        rng: np.random.Generator,
        spread: float = TASTE_SPREAD,
        topic_spread: float = TOPIC_SPREAD,
    ) -> Taste:
        """One individual around the means, clipped to [-1, 1] (rng draws dims, then topics)."""
        prefs = {d: _clip(means[d] + float(rng.normal(0.0, spread)), -1.0, 1.0) for d in DIMENSIONS}
        tops = {
            t: _clip(topics[t] + float(rng.normal(0.0, topic_spread)), -1.0, 1.0) for t in TOPICS
        }
        return cls(prefs, tops)

    def opposite(self) -> Taste:
        """The same person with every preference negated."""
        return Taste(
            {d: -v for d, v in self.prefs.items()}, {t: -v for t, v in self.topics.items()}
        )

    def topic_pref(self, topic: str | None) -> float:
        return 0.0 if topic is None else self.topics.get(topic, 0.0)

    def score(self, reading: Mapping[str, float]) -> float:
        """sum_d pref_d * reading_d: how much this person likes a reply's style."""
        return sum(self.prefs[d] * reading[d] for d in DIMENSIONS)
