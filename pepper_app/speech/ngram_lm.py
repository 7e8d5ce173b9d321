"""A domain n-gram language model for pocketsphinx, built from text the project ships.

`build_lm(sentences, out)` counts 1- to 3-grams of the sentences (words that
pocketsphinx's CMU dictionary cannot pronounce split a sentence, since no
pronunciation means no path through the decoder), smooths them by absolute
discounting with Katz back-off, and mixes the unigrams with the general en-us
model's: the `general_words` most probable general words join the vocabulary
and every unigram is `domain_weight` * domain + (1 - `domain_weight`) * general,
so a word the domain text never saw can still be recognised. It writes
`domain.lm` (ARPA), `domain.lm.bin` (pocketsphinx's binary form, when its
converter is available) and `domain.dict` (the pronunciations of the vocabulary).
"""

from __future__ import annotations

import math
import re
from collections import Counter, defaultdict
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

from pepper_app.core.errors import DataError
from pepper_app.speech.sphinx import import_pocketsphinx
from pepper_app.speech.wer import normalise

ARPA_NAME = "domain.lm"
BIN_NAME = "domain.lm.bin"
DICT_NAME = "domain.dict"
BOS, EOS = "<s>", "</s>"
LOG10_LOGMATH_BASE = math.log10(1.0001)
_SENTENCE_END = re.compile(r"[.!?;]+")


@dataclass(frozen=True)
class LmSummary:
    """What `build_lm` wrote and from how much text."""

    sentences: int
    words: int
    vocabulary: int
    oov_words: int
    ngrams: tuple[int, int, int]
    arpa: Path
    binary: Path | None
    dictionary: Path


def lm_file(directory: Path) -> Path | None:
    """The model in `directory` pocketsphinx should load: binary if built, else ARPA."""
    for name in (BIN_NAME, ARPA_NAME):
        if (directory / name).is_file():
            return directory / name
    return None


def split_sentences(texts: Iterable[str]) -> list[list[str]]:
    """Texts -> normalised word lists, one per sentence."""
    out: list[list[str]] = []
    for text in texts:
        for part in _SENTENCE_END.split(text):
            words = normalise(part).split()
            if words:
                out.append(words)
    return out


def read_cmudict(path: Path) -> dict[str, list[str]]:
    """Read a CMU dictionary: each word's pronunciation lines ("word PH ON ES", "word(2) ...")."""
    prons: dict[str, list[str]] = defaultdict(list)
    for line in path.read_text(encoding="utf-8", errors="replace").splitlines():
        head, _, rest = line.partition(" ")
        if rest:
            prons[re.sub(r"\(\d+\)$", "", head)].append(line)
    return prons


def build_lm(
    sentences: Iterable[str],
    out: Path,
    *,
    general_words: int = 3000,
    domain_weight: float = 0.8,
    discount: float = 0.5,
) -> LmSummary:
    """Write the domain model of `sentences` into `out` (see the module docstring).

    Raises:
        DataError: no sentence has a word the dictionary knows.
    """
    ps = import_pocketsphinx()
    model_dir = Path(ps.get_model_path()) / "en-us"
    prons = read_cmudict(model_dir / "cmudict-en-us.dict")
    pieces: list[list[str]] = []
    oov = words = count = 0
    for sentence in split_sentences(sentences):
        count += 1
        words += len(sentence)
        piece: list[str] = []
        for word in sentence:
            if word in prons:
                piece.append(word)
                continue
            oov += 1
            if piece:
                pieces.append(piece)
            piece = []
        if piece:
            pieces.append(piece)
    if not pieces:
        raise DataError("no sentence of the domain text has a word the CMU dictionary knows")

    counts: list[Counter[tuple[str, ...]]] = [Counter(), Counter(), Counter()]
    for piece in pieces:
        tokens = [BOS, *piece, EOS]
        for n in range(3):
            for i in range(len(tokens) - n):
                counts[n][tuple(tokens[i : i + n + 1])] += 1

    unigrams = _unigrams(counts[0], ps, model_dir, prons, general_words, domain_weight)
    bigrams = _discounted(counts[1], counts[0], discount)
    trigrams = _discounted(counts[2], counts[1], discount)
    uni_backoff = _backoffs(bigrams, lambda h, w: unigrams[w])

    def p2(h: str, w: str) -> float:
        return bigrams.get((h, w)) or uni_backoff.get((h,), 1.0) * unigrams[w]

    bi_backoff = _backoffs(trigrams, lambda h, w: p2(h[-1], w))

    out.mkdir(parents=True, exist_ok=True)
    arpa = out / ARPA_NAME
    _write_arpa(arpa, unigrams, uni_backoff, bigrams, bi_backoff, trigrams)
    dictionary = out / DICT_NAME
    vocab = sorted(w for w in unigrams if w not in (BOS, EOS))
    dictionary.write_text(
        "".join(line + "\n" for w in vocab for line in prons[w]), encoding="utf-8"
    )
    binary: Path | None = out / BIN_NAME
    try:
        model = ps.NGramModel.readfile(str(arpa))
        model.write(str(binary), ps.NGramModel.str_to_type("bin"))
    except (RuntimeError, ValueError, OSError):
        binary = None
    return LmSummary(
        sentences=count,
        words=words,
        vocabulary=len(vocab),
        oov_words=oov,
        ngrams=(len(unigrams), len(bigrams), len(trigrams)),
        arpa=arpa,
        binary=binary,
        dictionary=dictionary,
    )


def _unigrams(
    counts: Counter[tuple[str, ...]],
    ps: object,
    model_dir: Path,
    prons: dict[str, list[str]],
    general_words: int,
    domain_weight: float,
) -> dict[str, float]:
    """Mixed unigram probabilities (domain with the general model's most probable words)."""
    domain = {w[0]: c for w, c in counts.items() if w[0] != BOS}
    total = sum(domain.values())
    general: dict[str, float] = {}
    if general_words > 0:
        model = ps.NGramModel.readfile(str(model_dir / "en-us.lm.bin"))  # type: ignore[attr-defined]
        scored = []
        for word in prons:
            if "'" in word and word.startswith("'"):
                continue
            logp = model.prob([word])
            if logp > -500_000_000:
                scored.append((logp * LOG10_LOGMATH_BASE, word))
        scored.sort(reverse=True)
        candidates = {w for _, w in scored[:general_words]} | set(domain)
        for logp, word in scored:
            if word in candidates:
                general[word] = 10.0**logp
        norm = sum(general.values())
        general = {w: p / norm for w, p in general.items()}
    vocab = set(domain) | set(general)
    weight = domain_weight if general else 1.0
    probs = {
        w: weight * domain.get(w, 0) / total + (1 - weight) * general.get(w, 0.0) for w in vocab
    }
    floor = min(p for p in probs.values() if p > 0)
    probs = {w: max(p, floor) for w, p in probs.items()}
    norm = sum(probs.values())
    probs = {w: p / norm for w, p in probs.items()}
    probs[BOS] = 0.0
    return probs


def _discounted(
    counts: Counter[tuple[str, ...]], history_counts: Counter[tuple[str, ...]], discount: float
) -> dict[tuple[str, ...], float]:
    """Absolute-discounted conditional probabilities of the n-grams seen."""
    return {
        gram: (c - discount) / history_counts[gram[:-1]]
        for gram, c in counts.items()
        if c > discount
    }


def _backoffs(
    probs: dict[tuple[str, ...], float],
    lower: Callable[[tuple[str, ...], str], float],
) -> dict[tuple[str, ...], float]:
    """Katz back-off weight of each history: the mass left over, spread as the lower order."""
    seen: dict[tuple[str, ...], list[str]] = defaultdict(list)
    for gram in probs:
        seen[gram[:-1]].append(gram[-1])
    weights: dict[tuple[str, ...], float] = {}
    for history, followers in seen.items():
        left = 1.0 - sum(probs[(*history, w)] for w in followers)
        lower_left = 1.0 - sum(lower(history, w) for w in followers)
        weights[history] = max(left, 1e-12) / max(lower_left, 1e-12)
    return weights


def _write_arpa(
    path: Path,
    unigrams: dict[str, float],
    uni_backoff: dict[tuple[str, ...], float],
    bigrams: dict[tuple[str, ...], float],
    bi_backoff: dict[tuple[str, ...], float],
    trigrams: dict[tuple[str, ...], float],
) -> None:
    def log(p: float) -> str:
        return f"{math.log10(p):.4f}" if p > 0 else "-99.0000"

    lines = [
        "\\data\\",
        f"ngram 1={len(unigrams)}",
        f"ngram 2={len(bigrams)}",
        f"ngram 3={len(trigrams)}",
        "",
        "\\1-grams:",
    ]
    for word in sorted(unigrams):
        backoff = uni_backoff.get((word,))
        tail = f"\t{log(backoff)}" if backoff is not None else ""
        lines.append(f"{log(unigrams[word])}\t{word}{tail}")
    lines += ["", "\\2-grams:"]
    for gram in sorted(bigrams):
        backoff = bi_backoff.get(gram)
        tail = f"\t{log(backoff)}" if backoff is not None else ""
        lines.append(f"{log(bigrams[gram])}\t{' '.join(gram)}{tail}")
    lines += ["", "\\3-grams:"]
    lines += [f"{log(trigrams[gram])}\t{' '.join(gram)}" for gram in sorted(trigrams)]
    lines += ["", "\\end\\", ""]
    path.write_text("\n".join(lines), encoding="utf-8")
