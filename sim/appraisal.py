"""How a simulated person judges what the robot just said, from its text alone.

The appraisal is the simulator's own: it reads the utterance with `sim.taste.read`
(word lists and patterns, documented there with the guesses they embody) and
with the topic, repetition, relevance and stance readers below. It imports
nothing from the robot's side that reads a reply (`pepper_app.policy.quality`,
`pepper_app.policy.coherence`, any sentence encoder), so a learner on the robot
cannot win by sharing the simulator's scoring rule (tests/sim/test_taste.py
checks the imports). It judges GPT output and scripted lines the same way.

Read off each utterance (`features`):

- reading       the eight taste dimensions of `sim.taste.read` (length, asking,
                humour, formality, disclosure, sympathy, cheer, facts).
- topic         the topic whose words occur most; when several tie (the robot
                offers a choice), the one the person likes best; with none,
                the conversation's current topic carries on.
- repetition    word-set Jaccard overlap with the robot's previous utterance.
- relevance     how much the utterance takes up the person's last line
                (`lexical_relate`: shared content words and a shared topic, in
                [0, 1]); None when no line or no `relate` was given.
- incongruent   1 when the utterance's stance (`stance`: sympathy or cheer words
                from `sim.taste`'s lists, or both) does not suit the person's
                current emotion (`congruent`: sympathy to joy, cheer to sadness,
                a mixed stance to anyone), else 0; None without an emotion.

With the person's taste (`sim.taste.Taste`: preferences p_d over the dimensions
and p_t over topics, all in [-1, 1]):

    dV = 0.10 * sum_d p_d * r_d  +  0.10 * p_t  -  0.40 * max(0, repetition - 0.3)
         + 0.30 * (relevance - 0.15)  -  0.15 * incongruent
    dA = 0.08 * cheer + 0.03 * asking - 0.05 * sympathy - 0.04 * max(0, -length)
         + 0.15 * |dV|

so liked styles and topics please, disliked ones displease, taking up what they
said pleases and ignoring it displeases a little, sympathy for their joy or
cheering at their sadness displeases, gushing and questions excite, short or
sympathetic remarks soothe, and any strong reaction arouses (absent terms count
0). The gains are guesses, set so one reply's taste term moves valence by about
as much as one reply's topic (a tenth of the scale); decay toward the baseline
and noise (scaled by volatility) are the person's own dynamics, in `sim.human`.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass

from pepper_app.policy.vocabulary import TOPICS
from sim import taste as taste_model
from sim.personas import Persona
from sim.taste import Taste

Relate = Callable[[str, str], float]

TASTE_GAIN = 0.10
TOPIC_GAIN = 0.10
REPETITION_GAIN = 0.40
REPETITION_FREE = 0.3
RELEVANCE_GAIN = 0.30
RELEVANCE_PIVOT = 0.15
CONGRUENCE_GAIN = 0.15
NEGATIVE_EMOTIONS: frozenset[str] = frozenset(["anger", "sadness", "disgust", "fear"])
STOPWORDS: frozenset[str] = frozenset(
    " ".join(
        (
            "a an the and or but so to of in",
            "on at for with about from by as is are",
            "was were be been am i me my you your",
            "yours it its it's this that these those there here",
            "what how why when where which who do did does",
            "have has had not no yes just really very too",
            "so much more some any all can could would will",
            "should shall may might must i'm you're that's i've we",
            "us our they them their he she him her his",
            "hers oh well like get got go going one today",
            "now then than also",
        )
    ).split()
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


@dataclass(frozen=True)
class UtteranceFeatures:
    """What the appraisal read off one utterance (`reading` is `sim.taste.read`'s)."""

    words: int
    reading: dict[str, float]
    topics: tuple[str, ...]
    current_topic: str | None
    repetition: float
    relevance: float | None = None
    incongruent: float | None = None

    def topic_for(self, who: Taste | Persona) -> str | None:
        """The topic this person hears.

        Their favourite of the topics mentioned most, else the current one.
        """
        if not self.topics:
            return self.current_topic
        return max(self.topics, key=who.topic_pref)


def taste_of(who: Taste | Persona) -> Taste:
    """`who`'s taste: a Taste as it is, a persona's typical member's."""
    return who if isinstance(who, Taste) else who.typical_taste()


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


def _content(text: str) -> set[str]:
    """Content words of `text`, crudely stemmed (a trailing "s" dropped)."""
    out = set()
    for w in taste_model.words(text):
        if w in STOPWORDS or len(w) < 3:
            continue
        out.add(w[:-1] if w.endswith("s") and len(w) > 3 else w)
    return out


def lexical_relate(said: str, utterance: str) -> float:
    """How much `utterance` takes up `said`, in [0, 1]: the simulator's own reading.

    0.5 when they share a topic (`detect_topics`), plus 0.5 * min(1, shared content
    words / 2). A guess at what a listener notices, with no sentence encoder.
    """
    said_topics = set(detect_topics(taste_model.words(said)))
    reply_topics = set(detect_topics(taste_model.words(utterance)))
    shared = len(_content(said) & _content(utterance))
    return 0.5 * float(bool(said_topics & reply_topics)) + 0.5 * min(1.0, shared / 2)


def stance(reading: Mapping[str, float]) -> str:
    """The stance ("sympathy", "cheer", "mixed" or "neutral") of a `sim.taste.read` reading."""
    sympathy, cheer = reading["sympathy"] > 0, reading["cheer"] > 0
    if sympathy and cheer:
        return "mixed"
    return "sympathy" if sympathy else "cheer" if cheer else "neutral"


def congruent(emotion: str, reply_stance: str) -> bool:
    """Whether a reply of `reply_stance` suits a person feeling `emotion` (the sim's rule)."""
    if reply_stance == "mixed":
        return False
    if emotion in NEGATIVE_EMOTIONS:
        return reply_stance != "cheer"
    return reply_stance != "sympathy"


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
        relate: relevance of (said, utterance), e.g. `lexical_relate`.
    """
    words = _WORD.findall(utterance.lower())
    reading = taste_model.read(utterance)
    return UtteranceFeatures(
        words=len(words),
        reading=reading,
        topics=detect_topics(words),
        current_topic=current_topic,
        repetition=repetition(utterance, previous),
        relevance=relate(said, utterance) if relate is not None and said else None,
        incongruent=None if emotion is None else float(not congruent(emotion, stance(reading))),
    )


def appraise_features(f: UtteranceFeatures, who: Taste | Persona) -> tuple[float, float]:
    """(dV, dA) for already extracted features (the formula in the module docstring)."""
    taste = taste_of(who)
    r = f.reading
    dv = (
        TASTE_GAIN * taste.score(r)
        + TOPIC_GAIN * taste.topic_pref(f.topic_for(taste))
        - REPETITION_GAIN * max(0.0, f.repetition - REPETITION_FREE)
    )
    if f.relevance is not None:
        dv += RELEVANCE_GAIN * (f.relevance - RELEVANCE_PIVOT)
    if f.incongruent is not None:
        dv -= CONGRUENCE_GAIN * f.incongruent
    da = (
        0.08 * r["cheer"]
        + 0.03 * r["asking"]
        - 0.05 * r["sympathy"]
        - 0.04 * max(0.0, -r["length"])
        + 0.15 * abs(dv)
    )
    return dv, da


def appraise(
    utterance: str,
    who: Taste | Persona,
    current_topic: str | None,
    previous: str | None = None,
    *,
    said: str | None = None,
    emotion: str | None = None,
    relate: Relate | None = None,
) -> tuple[float, float]:
    """(delta valence, delta arousal) the utterance causes in a person of taste `who`.

    A persona stands for its typical member (`Persona.typical_taste`). `previous`
    is the robot's previous utterance, for the repetition penalty; `said`,
    `emotion` and `relate` add the relevance and congruence terms.
    """
    f = features(utterance, current_topic, previous, said=said, emotion=emotion, relate=relate)
    return appraise_features(f, who)
