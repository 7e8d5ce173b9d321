"""torch_threads = 0 (auto): one thread beside a GPT policy's worker, every core otherwise."""

from __future__ import annotations

import os
from dataclasses import replace

import torch

from pepper_app.config import AppConfig
from pepper_app.launch import NO_RECORD, LaunchOptions, open_session, torch_threads
from pepper_app.policy.config import PolicyConfig


def test_auto_is_one_thread_with_the_gpt_policy_and_every_core_without() -> None:
    config = AppConfig()
    assert config.runtime.torch_threads == 0 and config.policy.kind == "gpt"
    assert torch_threads(config, tree_uses_policy=True) == 1
    cores = os.cpu_count() or 1
    assert torch_threads(config, tree_uses_policy=False) == cores
    rules = replace(config, policy=PolicyConfig(kind="rules"))
    assert torch_threads(rules, tree_uses_policy=True) == cores
    fixed = replace(config, runtime=replace(config.runtime, torch_threads=3))
    assert torch_threads(fixed, tree_uses_policy=True) == 3


def test_a_session_applies_it(tmp_path) -> None:
    before = torch.get_num_threads()
    config = replace(
        AppConfig(policy=PolicyConfig(kind="rules")),
        runtime=replace(AppConfig().runtime, torch_threads=1),
    )
    try:
        torch.set_num_threads(2)
        with open_session(
            config, LaunchOptions(backend="sim", record=NO_RECORD, db=tmp_path / "s.sqlite")
        ):
            assert torch.get_num_threads() == 1
    finally:
        torch.set_num_threads(before)
