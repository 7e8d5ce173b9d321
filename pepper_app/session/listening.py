"""Listening set-up: the domain language model that pocketsphinx hears a session with.

It lives with the session, not the command line, because `run` builds the model on
first use as well as `pepper-app listen build-lm`; both take the text from here.
"""

from __future__ import annotations

import json
from typing import Any, TextIO

from pepper_app.speech.config import ListenConfig


def domain_texts() -> list[str]:
    """The conversation text the project ships, each sentence once."""
    from pepper_app.policy.corpus import DATA_DIR, default_corpus_path
    from sim.utterances import DEFAULT_BANK

    texts: list[str] = []
    for line in default_corpus_path().read_text(encoding="utf-8").splitlines():
        if line.strip():
            row = json.loads(line)
            texts += [row["user"], row["robot"], *(text for _, text in row["history"])]
    templates = json.loads((DATA_DIR / "templates.json").read_text(encoding="utf-8"))
    texts += [t for t in _strings(templates) if "{" not in t]
    for line in DEFAULT_BANK.read_text(encoding="utf-8").splitlines():
        if line.strip():
            texts.append(json.loads(line)["text"])
    return list(dict.fromkeys(t for t in texts if t.strip()))


def ensure_domain_lm(listen: ListenConfig, out: TextIO | None = None) -> None:
    """Build the domain LM into `listen.lm_dir` when pocketsphinx wants it and it is missing."""
    from pepper_app.speech.ngram_lm import build_lm, lm_file

    if listen.engine != "pocketsphinx" or not listen.domain_lm or lm_file(listen.lm_dir):
        return
    summary = build_lm(domain_texts(), listen.lm_dir)
    if out is not None:
        out.write(
            f"built the domain language model in {listen.lm_dir} "
            f"({summary.vocabulary} words; `pepper-app listen build-lm` rebuilds it)\n"
        )


def _strings(value: Any) -> list[str]:
    if isinstance(value, str):
        return [value]
    if isinstance(value, dict):
        return [s for k, v in value.items() if not str(k).startswith("_") for s in _strings(v)]
    if isinstance(value, list):
        return [s for v in value for s in _strings(v)]
    return []
