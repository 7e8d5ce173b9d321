"""The rule-based chit-chat: the control condition of a study and the safe fallback.

An answer is an acknowledgement in tune with the person's emotion and a
follow-up in the same key: sympathy and a gentle question for sadness, fear,
anger and disgust, cheer for joy, curiosity for surprise, a question on the
topic otherwise. The emotion is the detected one (`ctx.affect`, as the GPT
policy's prompt reads it) when that is not neutral, else the one the words
carry (`classify`: a small lexicon). The control condition's Respond never
passes the affect, so there the rules read only the words, and the baseline
still differs from the emotion-aware condition exactly by affect and learning.
Where the person named something of theirs ("my grandmother's funeral") the
answer echoes it ("your grandmother's funeral"). Choices are seeded and avoid
the recent lines.

`filler` is the short backchannel the Respond leaf says while a slow policy is
still thinking, in the same emotional key.
"""

from __future__ import annotations

import random
import re
import time
from collections import deque

from pepper_app.core.dialogue import PolicyContext, PolicyResponse
from pepper_app.policy.base import Policy
from pepper_app.policy.prompting import emotion_tag
from pepper_app.policy.safety import BLOCKLIST
from pepper_app.policy.vocabulary import TOPICS

FOLLOW_UPS: dict[str, tuple[str, ...]] = {
    "travel": (
        "Where would you like to travel next?",
        "What is the best place you have ever visited?",
        "Do you prefer travel to the mountains or to the sea?",
        "What do you pack first when you travel?",
    ),
    "food": (
        "What is your favourite food?",
        "Do you like to cook, or do you prefer to eat out?",
        "What food reminds you of home?",
        "Which new food would you like to try?",
    ),
    "music": (
        "What music do you listen to most?",
        "Do you play an instrument, or would you like to learn one?",
        "Which song always puts you in a good mood?",
        "Have you been to a concert or a music festival lately?",
    ),
    "movies": (
        "What is the last movie you watched?",
        "Do you prefer comedies or dramas when you watch movies?",
        "Which movie could you watch again and again?",
        "Do you watch movies at home or at the cinema?",
    ),
    "sports": (
        "Do you play any sports yourself?",
        "Which sports team do you follow?",
        "Do you prefer watching sports or playing them?",
        "What sport would you like to try one day?",
    ),
    "family": (
        "Do you have a big family?",
        "What do you like to do with your family at the weekend?",
        "Who in your family do you talk to most?",
        "Is there a family tradition you enjoy?",
    ),
    "work": (
        "What do you do for work?",
        "What is the best part of your work?",
        "How do you relax after work?",
        "What would be your dream work?",
    ),
    "pets": (
        "Do you have any pets?",
        "Are you more of a cat person or a dog person when it comes to pets?",
        "What pets did you have as a child?",
        "Which animal would you love to have as one of your pets?",
    ),
    "weather": (
        "What kind of weather do you like best?",
        "How is the weather where you live these days?",
        "What do you like to do when the weather is rainy?",
        "Do you prefer hot weather or cold weather?",
    ),
    "books": (
        "What are you reading at the moment, any good books?",
        "Which books did you love as a child?",
        "Do you prefer paper books or e-books?",
        "Which author of books would you like to meet?",
    ),
}

GENERIC_FOLLOW_UPS: tuple[str, ...] = (
    "Tell me more about {topic}.",
    "What else do you think about {topic}?",
    "What do you enjoy most about {topic}?",
)


_LEXICON_TEXT: dict[str, str] = {
    "sadness": """sad, sadly, unhappy, miserable, lonely, alone, miss, missed, missing, cry,
        cried, crying, tears, funeral, died, dead, death, passed away, grief, grieving,
        heartbroken, depressed, down, hospital, ill, cancer, divorce, broke up, dumped, lost,
        gone, hurts, disappointed, gloomy, hopeless""",
    "fear": """afraid, scared, scary, frightened, terrified, nervous, anxious, anxiety, worried,
        worry, worries, worrying, panic, panicking, fear, dread, dreading, stressed, stressful,
        tense, uneasy, what if""",
    "anger": """angry, furious, mad, annoyed, annoying, irritated, irritating, frustrated,
        frustrating, hate, hated, unfair, rude, yelled, shouted, cheated, lied, stole, stolen,
        ridiculous, outrageous, fed up, sick of, livid, insulted""",
    "disgust": """gross, disgusting, disgusted, yuck, ew, eww, revolting, nasty, rotten, mouldy,
        moldy, vile, stinks, stank, smelly, filthy, sickening, nauseous, vomit, slimy""",
    "surprise": """wow, no way, can't believe, cannot believe, unbelievable, surprised,
        surprising, surprise, shocked, shocking, suddenly, unexpected, out of nowhere,
        guess what, believe it or not, incredible""",
    "joy": """happy, glad, love, loved, lovely, great, wonderful, amazing, fantastic, awesome,
        excited, exciting, delighted, thrilled, won, win, promoted, promotion, engaged,
        celebrate, celebrating, fun, enjoy, enjoyed, best, beautiful, yay, proud, favourite,
        favorite, like, nice, good, cool, brilliant, perfect""",
}


def _entries(text: str) -> tuple[str, ...]:
    """The comma-separated entries of a word list, each with its words single-spaced."""
    return tuple(" ".join(entry.split()) for entry in text.split(","))


LEXICON: dict[str, tuple[str, ...]] = {e: _entries(t) for e, t in _LEXICON_TEXT.items()}
"""The words (and short phrases) that carry each emotion, for `classify`."""

NEGATIVE_EMOTIONS: tuple[str, ...] = ("sadness", "fear", "anger", "disgust")
_PRIORITY: tuple[str, ...] = (*NEGATIVE_EMOTIONS, "surprise", "joy")
"""Ties go to the first: cheering someone in pain is the worse mistake."""
_NEGATORS = frozenset(("not", "never", "no", "don't", "didn't", "isn't", "wasn't", "can't"))

ACKS: dict[str, tuple[str, ...]] = {
    "sadness": (
        "I'm so sorry to hear that.",
        "That sounds really hard.",
        "Oh no, I'm sorry. That must be painful.",
    ),
    "fear": (
        "That sounds stressful.",
        "It's natural to feel nervous about that.",
        "I can understand why you'd worry.",
    ),
    "anger": (
        "That sounds really frustrating.",
        "I can see why that would make you angry.",
        "That would annoy me too.",
    ),
    "disgust": (
        "Ugh, that sounds unpleasant.",
        "Yuck, that does sound awful.",
        "Oh no, how unpleasant.",
    ),
    "joy": ("That's wonderful!", "How lovely!", "That sounds great!", "I'm so happy for you!"),
    "surprise": ("Wow, really?", "No way!", "That's surprising!", "Oh, I didn't expect that!"),
    "question": (
        "Good question. I enjoy talking about {topic}.",
        "Let me think. I find {topic} fascinating.",
        "Interesting question. I like {topic} a lot.",
    ),
    "short": ("I see.", "Okay.", "Alright."),
    "none": ("I didn't quite hear you.", "Let's keep talking."),
    "neutral": ("Interesting.", "Oh, really?", "I see what you mean."),
}
"""Acknowledgements by what the person's answer was (`classify`, or the detected emotion)."""

ECHO_ACKS: dict[str, tuple[str, ...]] = {
    "sadness": ("I'm so sorry to hear about {echo}.", "I'm sorry about {echo}. That must be hard."),
    "fear": ("It's natural to feel nervous about {echo}.", "I can see why {echo} worries you."),
    "anger": ("That sounds really frustrating.",),
    "disgust": ("Ugh, that sounds unpleasant.",),
    "joy": ("That's great news about {echo}!", "How lovely to hear about {echo}!"),
    "surprise": ("Wow, {echo}? Really?",),
}
"""Acknowledgements that name what the person spoke of (`echo`)."""

EMOTION_FOLLOW_UPS: dict[str, tuple[str, ...]] = {
    "sadness": (
        "Do you want to talk about it?",
        "How are you holding up?",
        "Is there someone you can lean on right now?",
    ),
    "fear": (
        "What worries you most about it?",
        "Is there anything that would make it easier?",
        "What would help you feel calmer?",
    ),
    "anger": ("What happened?", "How did you deal with it?", "Is it sorted out now?"),
    "disgust": (
        "What did you do?",
        "Did you manage to get away from it?",
        "Has that happened before?",
    ),
    "surprise": ("How did that happen?", "What did you think when you found out?", "Tell me more!"),
}
"""Follow-ups in the key of a strong emotion (joy and calm answers get the topic's)."""

ECHO_FOLLOW_UPS: dict[str, tuple[str, ...]] = {
    "anger": ("What happened with {echo}?",),
    "disgust": ("What happened with {echo}?",),
    "joy": ("Tell me more about {echo}!",),
    "surprise": ("Tell me more about {echo}!",),
    "neutral": ("Tell me more about {echo}.",),
}

FILLERS: dict[str, tuple[str, ...]] = {
    "sadness": ("Oh no.", "Oh dear.", "Oh, I see."),
    "fear": ("Oh, I see.", "I understand.", "Oh."),
    "anger": ("Oh no.", "Oh, I see.", "Hmm, I see."),
    "disgust": ("Oh no.", "Ugh.", "Oh dear."),
    "joy": ("Oh!", "Ooh!", "Oh, nice!"),
    "surprise": ("Oh!", "Wow!", "Whoa."),
    "neutral": ("Hmm.", "Let me think.", "Well."),
}
"""Backchannels for a slow policy's wait, by the person's emotion (no cheer for grief)."""

_WORD = re.compile(r"[a-z']+")
_SENTENCE_END = re.compile(r"(?<=[.!?])\s+")
_POSSESSIVE = re.compile(r"\b(my|our)\s+([a-z' ]+)")
_ECHO_STOP = frozenset(
    _entries(
        """a, an, the, and, or, but, so, because, to, for, with, at, in, on, of, from, by, about,
        into, over, after, before, that, which, who, when, while, where, is, was, were, are, am,
        be, been, has, had, have, will, would, could, should, can, did, does, do, just, really,
        very, too, also, again, still, today, tonight, tomorrow, yesterday, this, last, next,
        now, then, morning, evening, week, month, year, weekend, said, told, got, went, came,
        left, ran, fell, made, took, gave, broke, lost, won, ate, saw, hurt, stole, kept, passed,
        died, lied, cried, tried,
        isn't, wasn't, doesn't, didn't, won't"""
    )
)
"""Where an echoed phrase ends: function words, common past-tense verbs, time words."""
_BLOCKED = frozenset(word for phrase in BLOCKLIST for word in phrase.split())
MAX_ECHO_WORDS = 3


class RulePolicy(Policy):
    """An acknowledgement and a follow-up in the key of the person's emotion (module docstring).

    Args:
        seed: the seed of the choices among equally fitting lines.
        memory: how many of its own recent answers it avoids repeating.
    """

    name = "rules"

    def __init__(self, *, seed: int = 0, memory: int = 6) -> None:
        self._rng = random.Random(seed)
        self._memory = max(1, memory)
        self._recent: deque[str] = deque(maxlen=self._memory)

    def reseed(self, seed: int) -> None:
        """Restart the choices from `seed` (a served request's own seed)."""
        self._rng.seed(seed)

    def respond(self, ctx: PolicyContext) -> PolicyResponse:
        start = time.perf_counter()
        kind = reply_kind(ctx)
        topic = ctx.topic if ctx.topic in TOPICS else self._rng.choice(TOPICS)
        said = [t.text for t in ctx.history if t.speaker == "robot"]
        found = echo(ctx.user_text) if kind not in ("none", "question") else None
        acks = ECHO_ACKS[kind] if found is not None and kind in ECHO_ACKS else ACKS[kind]
        ack = self._pick(tuple(a.format(echo=found, topic=topic) for a in acks), said)
        if kind in EMOTION_FOLLOW_UPS:
            follow_ups = EMOTION_FOLLOW_UPS[kind]
        else:
            follow_ups = FOLLOW_UPS[topic] + tuple(
                g.format(topic=topic) for g in GENERIC_FOLLOW_UPS
            )
        echoed = ECHO_FOLLOW_UPS.get("neutral" if kind == "short" else kind, ())
        preferred = tuple(e.format(echo=found) for e in echoed) if found is not None else ()
        question = self._pick(follow_ups, said, preferred=preferred)
        text = f"{ack} {question}"
        self._recent.append(text)
        return PolicyResponse(
            text=text,
            source=self.name,
            latency_s=time.perf_counter() - start,
            query=ctx.user_text,
        )

    def _pick(
        self, options: tuple[str, ...], said: list[str], *, preferred: tuple[str, ...] = ()
    ) -> str:
        """A seeded choice among the options not in the recent lines or in `said`.

        A fresh `preferred` option (one that names what the person spoke of) wins
        over the others.
        """
        recent = [*self._recent, *said[-self._memory :]]
        for group in (preferred, options):
            fresh = [o for o in group if not any(o in r for r in recent)]
            if fresh:
                return self._rng.choice(fresh)
        return self._rng.choice(list(options))


def reply_kind(ctx: PolicyContext) -> str:
    """What the answer to `ctx` acknowledges: the detected emotion, else `classify`'s.

    The detected emotion is `emotion_tag(ctx.affect)` (as the GPT prompt reads
    it); a neutral or unsure one leaves the words to decide.
    """
    detected = emotion_tag(ctx.affect)
    if detected != "neutral" and ctx.user_text.strip():
        return detected
    return classify(ctx.user_text)


def classify(text: str) -> str:
    """What an answer's words carry: "none", an emotion, "question", "short" or "neutral".

    The emotion is the `LEXICON` one with the most hits ("not happy" counts as
    sadness, "not worried" as nothing; joy words inside a question, "do you
    like music?", do not count);
    ties go to the negative emotions first. Without any, an answer with a
    sentence ending in "?" is a "question", one of three words or fewer "short".
    """
    words = _WORD.findall(text.lower())
    if not words:
        return "none"
    hits = dict.fromkeys(_PRIORITY, 0)
    sentences = [s for s in _SENTENCE_END.split(text.strip().lower()) if s]
    for sentence in sentences:
        _count(_WORD.findall(sentence), hits, asking=sentence.endswith("?"))
    best = max(_PRIORITY, key=lambda e: (hits[e], -_PRIORITY.index(e)))
    if hits[best] > 0:
        return best
    if any(sentence.endswith("?") for sentence in sentences):
        return "question"
    return "short" if len(words) <= 3 else "neutral"


def _count(words: list[str], hits: dict[str, int], *, asking: bool) -> None:
    """Add one sentence's `LEXICON` hits to `hits` (negation and questions as in `classify`)."""
    for emotion, entries in LEXICON.items():
        for entry in entries:
            parts = entry.split()
            for i in range(len(words) - len(parts) + 1):
                if words[i : i + len(parts)] != parts:
                    continue
                if emotion == "joy" and asking:
                    continue
                if any(w in _NEGATORS for w in words[max(0, i - 2) : i]):
                    if emotion == "joy":
                        hits["sadness"] += 1
                    continue
                hits[emotion] += 1


def echo(text: str) -> str | None:
    """What the person named of theirs, as the robot says it ("my dog" -> "your dog").

    The words after the first "my"/"our" up to a function word, a past-tense
    verb or a time word, at most `MAX_ECHO_WORDS`; None when there is no
    such phrase or it holds a blocklisted word.
    """
    match = _POSSESSIVE.search(text.lower().replace("’", "'"))
    if match is None:
        return None
    kept: list[str] = []
    for word in match.group(2).split():
        past_tense = len(word) > 4 and word.endswith("ed")
        if word in _ECHO_STOP or past_tense or len(kept) == MAX_ECHO_WORDS:
            break
        kept.append(word)
    if not kept or any(w.strip("'") in _BLOCKED for w in kept):
        return None
    return "your " + " ".join(kept)


def filler(emotion: str, turn_index: int) -> str:
    """A short backchannel in the key of `emotion` (one of `EMOTIONS`), varying by turn."""
    options = FILLERS.get(emotion, FILLERS["neutral"])
    return options[turn_index % len(options)]
