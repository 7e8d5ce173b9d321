"""torch_threads = 0 (auto): every core for a virtual-clock sim session without an LM, else 1."""

from __future__ import annotations

import os
from dataclasses import replace

import torch

from pepper_app.policy.config import PolicyConfig
from pepper_app.session.app_config import AppConfig
from pepper_app.session.assembly import NO_RECORD, LaunchOptions, open_session, torch_threads


def test_auto_is_every_core_only_for_a_virtual_clock_session_without_an_lm() -> None:
    config = AppConfig()
    assert config.runtime.torch_threads == 0 and config.policy.kind == "gpt"
    assert torch_threads(config, True, "sim") == 1
    cores = os.cpu_count() or 1
    assert torch_threads(config, False, "sim") == cores
    rules = replace(config, policy=PolicyConfig(kind="rules"))
    assert torch_threads(rules, True, "sim") == cores
    assert torch_threads(rules, True, "naoqi") == 1
    realtime = replace(rules, runtime=replace(rules.runtime, realtime=True))
    assert torch_threads(realtime, True, "sim") == 1
    fixed = replace(config, runtime=replace(config.runtime, torch_threads=3))
    assert torch_threads(fixed, True, "naoqi") == 3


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
