"""The reward a PPO run scores with, by its `--reward` spec, and the coherence term beside it.

`minilm` is the packaged text affect model's psychological reward; `lm` an
Algorithm-1 head on the policy's own LM, fit on MELD once into OUT/reward_lm and
reused after; `lm:DIR` a saved head.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pepper_app.core.errors import UsageError

if TYPE_CHECKING:
    from pepper_app.policy.coherence_reward import CoherenceReward, CoherenceRewardConfig
    from pepper_app.policy.reward import RewardModel

REWARDS = ("minilm", "lm")


def check_reward_spec(spec: str) -> None:
    """Raise `UsageError` unless `spec` is 'minilm', 'lm' or 'lm:DIR'."""
    kind = spec.split(":", 1)[0]
    if kind not in REWARDS or (kind == "minilm" and spec != "minilm"):
        raise UsageError(f"--reward {spec!r}: expected 'minilm', 'lm' or 'lm:DIR'")


def build_reward(
    spec: str,
    out: Path | None,
    meld: Path | None,
    lm: Any,
    tokenizer: Any,
    lm_name: str,
    *,
    say: Callable[[str], None] = print,
) -> RewardModel:
    """The reward model named by `spec` (an LM head is fit on MELD once, then reused).

    Raises:
        UsageError: `spec` is 'lm', no head is saved under `out` and no `meld` is given.
    """
    from pepper_app.policy.reward import LMRewardModel, MiniLMRewardModel

    if spec == "minilm":
        return MiniLMRewardModel()
    if spec.startswith("lm:"):
        return LMRewardModel.load(Path(spec[3:]), lm, tokenizer)
    head_dir = None if out is None else out / "reward_lm"
    if head_dir is not None and head_dir.is_dir():
        return LMRewardModel.load(head_dir, lm, tokenizer)
    if meld is None:
        raise UsageError(
            "--reward lm: no reward head yet; give --meld DIR (MELD train/dev CSVs) to fit one, "
            "or --reward lm:DIR for a saved head"
        )
    from pepper_app.affect.meld import load_meld, split_path

    train = load_meld(split_path(meld, "train"))
    dev = load_meld(split_path(meld, "dev"))
    say(f"fitting the LM reward head on MELD ({len(train)} train, {len(dev)} dev) ...")
    model, report = LMRewardModel.fit(lm, tokenizer, train, dev)
    say(
        f"reward head: dev weighted-F1 {report.dev_weighted_f1:.3f}, accuracy "
        f"{report.dev_accuracy:.3f}, (V, A) MSE {report.dev_va_mse:.3f}"
    )
    if head_dir is not None:
        model.save(head_dir, lm_name=lm_name, report=report)
    return model


def build_coherence(config: CoherenceRewardConfig, reward: RewardModel) -> CoherenceReward | None:
    """The training coherence term (None when off), reading stances with the text model.

    The MiniLM reward's text model is reused; with an LM reward head the packaged
    text model is loaded for the stance.
    """
    if not config.active:
        return None
    from pepper_app.policy.coherence_reward import CoherenceReward
    from pepper_app.policy.reward import MiniLMRewardModel

    if isinstance(reward, MiniLMRewardModel):
        text_model = reward.model
    else:
        from pepper_app.affect.text import TextAffectModel

        text_model = TextAffectModel.load_default()

    def emotions(texts: Sequence[str]) -> Any:
        return text_model.predict_arrays(list(texts))[0]

    return CoherenceReward(config, emotions=emotions)
