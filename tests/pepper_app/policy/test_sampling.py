"""The one decoding loop: batches equal single rows, stops, pad after a stop, top-k/top-p."""

from __future__ import annotations

from typing import Any

import pytest
import torch

from pepper_app.core.errors import ConfigError
from pepper_app.policy.sampling import (
    MASKED_LOGIT,
    Decoding,
    Step,
    left_pad,
    process_logits,
    sample_tokens,
)

PROMPTS = [
    "Robot: Shall we talk about travel? User:",
    "Robot: Do you have a pet? User: a cat",
    "User: hi\nRobot:",
]


@pytest.fixture(scope="module")
def lm(tiny_lm: Any) -> Any:
    model, _ = tiny_lm(4)
    return model


@pytest.fixture(scope="module")
def prompts(tiny_tokenizer: Any) -> list[list[int]]:
    return [tiny_tokenizer(p)["input_ids"] for p in PROMPTS]


def _stops(tokenizer: Any, vocab: int) -> torch.Tensor:
    """Sentence ends and line breaks end a row (eos is this tokenizer's pad)."""
    table = torch.zeros(vocab, dtype=torch.bool)
    for i, piece in enumerate(tokenizer.batch_decode([[i] for i in range(len(tokenizer))])):
        table[i] = "\n" in piece or piece.rstrip().endswith((".", "!", "?"))
    return table


@pytest.fixture(scope="module")
def decoding(lm: Any, tiny_tokenizer: Any) -> Decoding:
    vocab = lm.get_output_embeddings().weight.shape[0]
    return Decoding(
        pad_id=tiny_tokenizer.eos_token_id,
        stops=_stops(tiny_tokenizer, vocab),
        max_new_tokens=16,
    )


def _seeded(*seeds: int) -> list[torch.Generator]:
    return [torch.Generator().manual_seed(s) for s in seeds]


def test_a_batch_gives_each_prompt_its_rows_and_generator_state_alone(
    lm: Any, prompts: list[list[int]], decoding: Decoding
) -> None:
    """Left padding, the copied cache and per-prompt generators change nothing."""
    generators = _seeded(11, 12, 13)
    batch = sample_tokens(lm, prompts, decoding, generators, rows_per_prompt=3)
    assert batch.tokens.shape[0] == 9
    groups = batch.groups()
    for prompt, seed, group, generator in zip(
        prompts, (11, 12, 13), groups, generators, strict=True
    ):
        (alone_generator,) = _seeded(seed)
        alone = sample_tokens(lm, [prompt], decoding, alone_generator, rows_per_prompt=3)
        assert alone.rows() == group
        assert torch.equal(alone_generator.get_state(), generator.get_state())
    assert len({tuple(r) for g in groups for r in g}) > 3  # rows differ: the test could fail


def test_one_row_is_the_single_row_path(
    lm: Any, prompts: list[list[int]], decoding: Decoding
) -> None:
    (a,) = _seeded(5)
    (b,) = _seeded(5)
    one = sample_tokens(lm, prompts[:1], decoding, a)
    again = sample_tokens(lm, prompts[:1], decoding, [b])
    assert one.rows() == again.rows()
    assert torch.equal(one.tokens, again.tokens)


def test_stop_tokens_end_a_row_and_a_row_that_stopped_gets_pad(
    lm: Any, prompts: list[list[int]], decoding: Decoding
) -> None:
    decoded = sample_tokens(lm, prompts, decoding, _seeded(1, 2, 3), rows_per_prompt=8)
    stops, pad = decoding.stops, decoding.pad_id
    assert bool(decoded.stopped.any())
    for row, tokens, length, stopped in zip(
        decoded.rows(),
        decoded.tokens.tolist(),
        decoded.lengths.tolist(),
        decoded.stopped.tolist(),
        strict=True,
    ):
        assert not any(stops[t] for t in row)  # a stop token ends the row and is dropped
        assert row == tokens[:length]
        if stopped:
            assert stops[tokens[length]]
            assert tokens[length + 1 :] == [pad] * (len(tokens) - length - 1)
        else:
            assert length == len(tokens) and pad not in tokens
    # Drawing stops once every row has ended.
    assert decoded.tokens.shape[1] == min(decoding.max_new_tokens, int(decoded.lengths.max()) + 1)


def test_a_table_that_stops_everything_ends_every_row_at_once(
    lm: Any, prompts: list[list[int]], decoding: Decoding
) -> None:
    everything = Decoding(
        pad_id=decoding.pad_id, stops=torch.ones_like(decoding.stops), max_new_tokens=9
    )
    decoded = sample_tokens(lm, prompts, everything, _seeded(0, 1, 2), rows_per_prompt=2)
    assert decoded.tokens.shape == (6, 1)
    assert decoded.rows() == [[]] * 6


def test_without_pad_ended_a_stopped_row_keeps_drawing_and_pad_never_appears(
    lm: Any, prompts: list[list[int]], decoding: Decoding
) -> None:
    """PPO's mode: what follows the stop is masked by the caller, so it must not be pad."""
    keep = Decoding(
        pad_id=decoding.pad_id, stops=decoding.stops, max_new_tokens=16, pad_ended=False
    )
    (a,), (b,) = _seeded(3), _seeded(3)
    drawing = sample_tokens(lm, prompts, keep, a)
    padded = sample_tokens(lm, prompts, decoding, b)
    assert not (drawing.tokens == decoding.pad_id).any()
    assert drawing.rows() == padded.rows()  # a row is the same up to its stop


def _greedy(model: Any, prompt: list[int], decoding: Decoding) -> list[int]:
    """Argmax decoding without a cache, pad excluded, up to the first stop token."""
    ids = list(prompt)
    out: list[int] = []
    with torch.no_grad():
        for _ in range(decoding.max_new_tokens):
            logits = model(input_ids=torch.tensor([ids])).logits[0, -1].clone()
            logits[decoding.pad_id] = float("-inf")
            token = int(logits.argmax())
            if decoding.stops[token]:
                break
            out.append(token)
            ids.append(token)
    return out


def test_top_k_one_is_greedy(lm: Any, prompts: list[list[int]], decoding: Decoding) -> None:
    greedy = Decoding(pad_id=decoding.pad_id, stops=decoding.stops, max_new_tokens=10, top_k=1)
    expected = [_greedy(lm, p, greedy) for p in prompts]
    for seeds in ((0, 1, 2), (7, 8, 9)):
        decoded = sample_tokens(lm, prompts, greedy, _seeded(*seeds), rows_per_prompt=2)
        assert [group[0] for group in decoded.groups()] == expected
        assert all(group[0] == group[1] for group in decoded.groups())


def test_a_model_without_a_cache_decodes_the_same(
    lm: Any, prompts: list[list[int]], decoding: Decoding
) -> None:
    calls: list[int] = []

    def uncached(**kwargs: Any) -> Any:
        kwargs.pop("cache", None)
        kwargs["use_cache"] = False
        calls.append(kwargs["input_ids"].shape[1])
        return lm(**kwargs)

    (a,), (b,) = _seeded(21), _seeded(21)
    cached = sample_tokens(lm, prompts, decoding, [a, *_seeded(1, 2)], rows_per_prompt=2)
    plain = sample_tokens(uncached, prompts, decoding, [b, *_seeded(1, 2)], rows_per_prompt=2)
    assert plain.rows() == cached.rows()
    assert calls == sorted(calls) and len(set(calls)) == len(calls)  # the whole sequence each step


def test_the_hook_sees_each_step_on_the_processed_logits(
    lm: Any, prompts: list[list[int]], decoding: Decoding
) -> None:
    steps: list[Step] = []
    decoded = sample_tokens(lm, prompts, decoding, torch.Generator(), on_step=steps.append)
    assert [s.index for s in steps] == list(range(decoded.tokens.shape[1]))
    for step in steps:
        assert torch.equal(step.token.squeeze(1), decoded.tokens[:, step.index])
        assert bool((step.logits[:, decoding.pad_id] == MASKED_LOGIT).all())


def test_process_logits_masks_pad_and_applies_temperature_top_k_top_p() -> None:
    stops = torch.zeros(5, dtype=torch.bool)
    logits = torch.tensor([[3.0, 2.0, 1.0, 0.0, 9.0]])
    plain = process_logits(logits, Decoding(pad_id=4, stops=stops, max_new_tokens=1))
    assert plain[0, 4] == MASKED_LOGIT and torch.equal(plain[0, :4], logits[0, :4])
    assert logits[0, 4] == 9.0  # the input is not changed
    hot = process_logits(logits, Decoding(pad_id=4, stops=stops, max_new_tokens=1, temperature=2))
    assert torch.equal(hot[0, :4], logits[0, :4] / 2)

    def kept(**settings: Any) -> list[int]:
        x = process_logits(logits, Decoding(pad_id=4, stops=stops, max_new_tokens=1, **settings))
        return [i for i in range(5) if x[0, i] > MASKED_LOGIT]

    assert kept(top_k=2) == [0, 1]
    # softmax(3, 2, 1, 0) = 0.64, 0.24, 0.09, 0.03: the smallest set reaching top_p.
    assert kept(top_p=0.5) == [0]
    assert kept(top_p=0.8) == [0, 1]
    assert kept(top_p=0.95) == [0, 1, 2]
    assert kept(top_p=1.0) == [0, 1, 2, 3]


def test_left_pad_puts_prompts_at_the_right() -> None:
    ids, mask = left_pad([[5, 6, 7], [8]], pad_id=0)
    assert ids.tolist() == [[5, 6, 7], [0, 0, 8]]
    assert mask.tolist() == [[1, 1, 1], [0, 0, 1]]


def test_bad_settings_and_arguments_are_typed_errors(lm: Any, decoding: Decoding) -> None:
    stops = decoding.stops
    with pytest.raises(ConfigError, match="max_new_tokens"):
        Decoding(pad_id=0, stops=stops, max_new_tokens=0)
    with pytest.raises(ConfigError, match="temperature"):
        Decoding(pad_id=0, stops=stops, max_new_tokens=4, temperature=0.0)
    with pytest.raises(ConfigError, match="top_p"):
        Decoding(pad_id=0, stops=stops, max_new_tokens=4, top_p=1.5)
    with pytest.raises(ConfigError, match="top_k"):
        Decoding(pad_id=0, stops=stops, max_new_tokens=4, top_k=-1)
    with pytest.raises(ValueError, match="generators"):
        sample_tokens(lm, [[1, 2], [3]], decoding, _seeded(1, 2, 3))
    with pytest.raises(ValueError, match="empty prompt"):
        sample_tokens(lm, [[1, 2], []], decoding, torch.Generator())
    with pytest.raises(ValueError, match="no prompts"):
        sample_tokens(lm, [], decoding, torch.Generator())
    with pytest.raises(ValueError, match="rows_per_prompt"):
        sample_tokens(lm, [[1]], decoding, torch.Generator(), rows_per_prompt=0)
