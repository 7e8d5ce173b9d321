"""How a simulated person judges what the robot just said, from its text alone.

The appraisal reads surface features of the utterance (it never sees a style or
emotion label), so it judges GPT output and scripted lines the same way:

- question      1 if the utterance asks something ("?"), else 0.
- enthusiastic  0.35 per "!" plus 0.25 per positive word (great, amazing, love ...),
                capped at 1.
- brief         1 for <= 6 words, falling linearly to 0 at 16 words.
- empathetic    0.6 per empathy phrase ("I understand", "that sounds", "I'm sorry",
                "how do you feel" ...), capped at 1.
- informative   0.35 per informative marker (a number, "because", "in fact",
                "for example", "did you know" ...) plus 0.03 per word beyond 12,
                capped at 1.
- topic         the topic whose words occur most; when several tie (the robot
                offers a choice), the one the persona likes best; with none,
                the conversation's current topic carries on.
- repetition    word-set Jaccard overlap with the robot's previous utterance.

Two terms read what a person notices about sense, where the hearer supplies what
they last said and how they feel (`features(..., said=, emotion=, relate=)`):

- relevance     cosine similarity of the utterance to the person's last line under
                plain all-MiniLM-L6-v2 (`pepper_app.policy.coherence.embed`, the
                encoder files the text model is built on: no new weights); None
                when no line or no encoder was given.
- incongruent   1 when the utterance's stance (sympathy, cheer, mixed; read from
                phrases by `pepper_app.policy.quality.stance`) does not suit the
                person's current emotion by `quality.congruent` (sympathy to joy,
                cheer to sadness ...), else 0; None without an emotion.

With the persona's style preferences p_s and topic preference p_t (all in [-1, 1]):

    dV = 0.12 * sum_s p_s * f_s  +  0.10 * p_t  -  0.40 * max(0, repetition - 0.3)
         + 0.30 * (relevance - 0.20)  -  0.15 * incongruent
    dA = 0.08 * enthusiastic + 0.03 * question - 0.05 * empathetic - 0.04 * brief
         + 0.15 * |dV|

so liked styles and topics please, disliked ones displease, an answer about what
they said pleases and one about anything else (below 0.20, about where replies
re-paired with other lines sit) displeases, sympathy for their joy or cheering at
their sadness displeases, gushing and questions excite, calm short or empathic
remarks soothe, and any strong reaction arouses (absent terms count 0).
Decay toward the baseline and noise (scaled by volatility) are the person's own
dynamics, in `sim.human`.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass

from pepper_app.policy.quality import congruent, stance
from pepper_app.policy.vocabulary import STYLES, TOPICS
from sim.personas import Persona

Relate = Callable[[str, str], float]

STYLE_GAIN = 0.12
TOPIC_GAIN = 0.10
REPETITION_GAIN = 0.40
REPETITION_FREE = 0.3
RELEVANCE_GAIN = 0.30
RELEVANCE_PIVOT = 0.20
CONGRUENCE_GAIN = 0.15

POSITIVE_WORDS: frozenset[str] = frozenset(
    [
        "great",
        "wonderful",
        "amazing",
        "awesome",
        "fantastic",
        "love",
        "lovely",
        "exciting",
        "excited",
        "brilliant",
        "fun",
        "delightful",
        "incredible",
        "wow",
        "yay",
        "super",
        "perfect",
        "beautiful",
        "best",
        "marvellous",
        "marvelous",
        "terrific",
        "cool",
        "fabulous",
        "thrilled",
        "thrilling",
        "glad",
        "happy",
        "nice",
        "excellent",
        "superb",
        "splendid",
        "adore",
    ]
)

EMPATHY_PHRASES: tuple[str, ...] = (
    "i understand",
    "i see how",
    "that sounds",
    "sounds like",
    "i'm sorry",
    "i am sorry",
    "how do you feel",
    "how are you feeling",
    "that must",
    "must be",
    "i hear you",
    "it's okay",
    "it is okay",
    "that's okay",
    "that makes sense",
    "i can imagine",
    "you feel",
    "take your time",
    "thank you for sharing",
    "i know what you mean",
)

INFORMATIVE_MARKERS: tuple[str, ...] = (
    "because",
    "in fact",
    "actually",
    "for example",
    "for instance",
    "did you know",
    "research",
    "studies",
    "percent",
    "according to",
    "which means",
    "the reason",
    "on average",
    "typically",
    "usually",
    "historically",
)

TOPIC_WORDS: dict[str, frozenset[str]] = {
    "travel": frozenset(
        [
            "travel",
            "travelling",
            "traveling",
            "trip",
            "trips",
            "holiday",
            "holidays",
            "vacation",
            "journey",
            "flight",
            "flights",
            "abroad",
            "country",
            "countries",
            "city",
            "cities",
            "beach",
            "visit",
            "visited",
            "tourist",
            "hotel",
            "passport",
            "train",
            "road",
        ]
    ),
    "food": frozenset(
        [
            "food",
            "foods",
            "eat",
            "eating",
            "cook",
            "cooking",
            "recipe",
            "recipes",
            "dinner",
            "lunch",
            "breakfast",
            "meal",
            "restaurant",
            "pasta",
            "pizza",
            "bread",
            "cake",
            "dish",
            "dishes",
            "kitchen",
            "taste",
            "delicious",
        ]
    ),
    "music": frozenset(
        [
            "music",
            "song",
            "songs",
            "sing",
            "singing",
            "band",
            "bands",
            "concert",
            "concerts",
            "guitar",
            "piano",
            "album",
            "albums",
            "listen",
            "listening",
            "melody",
            "playlist",
            "jazz",
            "rock",
        ]
    ),
    "movies": frozenset(
        [
            "movie",
            "movies",
            "film",
            "films",
            "cinema",
            "actor",
            "actors",
            "actress",
            "director",
            "watch",
            "watched",
            "series",
            "show",
            "shows",
            "scene",
            "screen",
        ]
    ),
    "sports": frozenset(
        [
            "sport",
            "sports",
            "football",
            "soccer",
            "tennis",
            "basketball",
            "game",
            "games",
            "match",
            "team",
            "teams",
            "run",
            "running",
            "swim",
            "swimming",
            "gym",
            "exercise",
            "training",
        ]
    ),
    "family": frozenset(
        [
            "family",
            "families",
            "parents",
            "mother",
            "father",
            "mom",
            "dad",
            "sister",
            "brother",
            "children",
            "kids",
            "son",
            "daughter",
            "grandparents",
            "grandmother",
            "grandfather",
            "cousin",
            "relatives",
        ]
    ),
    "work": frozenset(
        [
            "work",
            "working",
            "job",
            "jobs",
            "office",
            "career",
            "colleague",
            "colleagues",
            "boss",
            "project",
            "projects",
            "meeting",
            "meetings",
            "deadline",
            "deadlines",
            "business",
            "profession",
        ]
    ),
    "pets": frozenset(
        [
            "pet",
            "pets",
            "dog",
            "dogs",
            "cat",
            "cats",
            "puppy",
            "kitten",
            "animal",
            "animals",
            "bird",
            "birds",
            "fish",
            "hamster",
            "rabbit",
            "walkies",
            "vet",
        ]
    ),
    "weather": frozenset(
        [
            "weather",
            "rain",
            "raining",
            "rainy",
            "sun",
            "sunny",
            "snow",
            "snowing",
            "cold",
            "hot",
            "warm",
            "wind",
            "windy",
            "storm",
            "cloudy",
            "temperature",
            "forecast",
            "season",
        ]
    ),
    "books": frozenset(
        [
            "book",
            "books",
            "read",
            "reading",
            "novel",
            "novels",
            "author",
            "authors",
            "story",
            "stories",
            "library",
            "chapter",
            "poem",
            "poetry",
            "writer",
            "page",
            "pages",
        ]
    ),
}

_WORD = re.compile(r"[a-z0-9']+")
_NUMBER = re.compile(r"\d")


@dataclass(frozen=True)
class UtteranceFeatures:
    """What the appraisal read off one utterance; every style value is in [0, 1]."""

    words: int
    style: dict[str, float]
    topics: tuple[str, ...]
    current_topic: str | None
    repetition: float
    relevance: float | None = None
    incongruent: float | None = None

    def topic_for(self, persona: Persona) -> str | None:
        """The topic this persona hears.

        Their favourite of the topics mentioned most, else the current one.
        """
        if not self.topics:
            return self.current_topic
        return max(self.topics, key=persona.topic_pref)


def _clip01(x: float) -> float:
    return max(0.0, min(1.0, x))


def _count_phrases(text: str, phrases: tuple[str, ...]) -> int:
    return sum(text.count(p) for p in phrases)


def detect_topics(words: list[str]) -> tuple[str, ...]:
    """The topics with the most topic words (in `TOPICS` order); empty if none."""
    counts = {t: sum(1 for w in words if w in TOPIC_WORDS[t]) for t in TOPICS}
    best = max(counts.values())
    return () if best == 0 else tuple(t for t in TOPICS if counts[t] == best)


def repetition(utterance: str, previous: str | None) -> float:
    """Jaccard overlap of the two utterances' word sets (0 when there is no previous)."""
    if not previous:
        return 0.0
    a = set(_WORD.findall(utterance.lower()))
    b = set(_WORD.findall(previous.lower()))
    if not a or not b:
        return 0.0
    return len(a & b) / len(a | b)


def semantic_relate(said: str, utterance: str) -> float:
    """Cosine similarity of two lines under plain all-MiniLM-L6-v2 (loaded once)."""
    from pepper_app.policy.coherence import embed

    rows = embed([said, utterance])
    return float(rows[0] @ rows[1])


def features(
    utterance: str,
    current_topic: str | None = None,
    previous: str | None = None,
    *,
    said: str | None = None,
    emotion: str | None = None,
    relate: Relate | None = None,
) -> UtteranceFeatures:
    """What a person reads off `utterance` (the module docstring lists each feature).

    Args:
        utterance: what the robot said.
        current_topic: the conversation's topic before it.
        previous: the robot's previous utterance (repetition).
        said: the person's last line, for relevance (with `relate`).
        emotion: the person's current emotion, for congruence.
        relate: similarity of (said, utterance), e.g. `semantic_relate`.
    """
    text = utterance.lower()
    words = _WORD.findall(text)
    n = len(words)
    positives = sum(1 for w in words if w in POSITIVE_WORDS)
    informative = _count_phrases(text, INFORMATIVE_MARKERS) + (1 if _NUMBER.search(text) else 0)
    style = {
        "question": 1.0 if "?" in utterance else 0.0,
        "enthusiastic": _clip01(0.35 * utterance.count("!") + 0.25 * positives),
        "brief": _clip01((16 - n) / 10) if n > 0 else 0.0,
        "empathetic": _clip01(0.6 * _count_phrases(text, EMPATHY_PHRASES)),
        "informative": _clip01(0.35 * informative + 0.03 * max(0, n - 12)),
    }
    return UtteranceFeatures(
        words=n,
        style=style,
        topics=detect_topics(words),
        current_topic=current_topic,
        repetition=repetition(utterance, previous),
        relevance=relate(said, utterance) if relate is not None and said else None,
        incongruent=None if emotion is None else float(not congruent(emotion, stance(utterance))),
    )


def appraise_features(f: UtteranceFeatures, persona: Persona) -> tuple[float, float]:
    """(dV, dA) for already extracted features (the formula in the module docstring)."""
    style_score = sum(persona.style_prefs[s] * f.style[s] for s in STYLES)
    dv = (
        STYLE_GAIN * style_score
        + TOPIC_GAIN * persona.topic_pref(f.topic_for(persona))
        - REPETITION_GAIN * max(0.0, f.repetition - REPETITION_FREE)
    )
    if f.relevance is not None:
        dv += RELEVANCE_GAIN * (f.relevance - RELEVANCE_PIVOT)
    if f.incongruent is not None:
        dv -= CONGRUENCE_GAIN * f.incongruent
    da = (
        0.08 * f.style["enthusiastic"]
        + 0.03 * f.style["question"]
        - 0.05 * f.style["empathetic"]
        - 0.04 * f.style["brief"]
        + 0.15 * abs(dv)
    )
    return dv, da


def appraise(
    utterance: str,
    persona: Persona,
    current_topic: str | None,
    previous: str | None = None,
    *,
    said: str | None = None,
    emotion: str | None = None,
    relate: Relate | None = None,
) -> tuple[float, float]:
    """(delta valence, delta arousal) the utterance causes in a person of `persona`.

    `previous` is the robot's previous utterance, for the repetition penalty;
    `said`, `emotion` and `relate` add the relevance and congruence terms.
    """
    f = features(utterance, current_topic, previous, said=said, emotion=emotion, relate=relate)
    return appraise_features(f, persona)
