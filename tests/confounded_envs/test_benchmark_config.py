"""SACConfig and RunConfig check themselves: each bad value is one UserError line naming
the field and what it must be; every field has a doc (the ``benchmark run`` help)."""

from __future__ import annotations

import dataclasses

import pytest

from confounded_envs.benchmark.config import RunConfig, SACConfig
from confounded_envs.config_fields import KINDS, field_docs
from confounded_envs.errors import UserError

ENV = "ConfoundedHopper-v5-mask2"


@pytest.mark.parametrize(
    ("bad", "says"),
    [
        ({"policy_lr": 0.0}, "policy_lr must be a finite number > 0, got 0.0"),
        ({"q_lr": -1e-3}, "q_lr must be a finite number > 0, got -0.001"),
        ({"q_lr": float("nan")}, "q_lr must be a finite number > 0, got nan"),
        ({"batch_size": 0}, "batch_size must be an integer > 0, got 0"),
        ({"batch_size": 64.0}, "batch_size must be an integer > 0, got 64.0"),
        ({"ent_coef": -0.1}, "ent_coef must be a finite number >= 0, got -0.1"),
        ({"gamma": 0.0}, "gamma must be a number in (0, 1], got 0.0"),
        ({"gamma": 1.01}, "gamma must be a number in (0, 1], got 1.01"),
        ({"tau": 0.0}, "tau must be a number in (0, 1], got 0.0"),
        ({"tau": 2.0}, "tau must be a number in (0, 1], got 2.0"),
        ({"train_freq": 0}, "train_freq must be an integer > 0, got 0"),
        ({"gradient_steps": -1}, "gradient_steps must be an integer > 0, got -1"),
        ({"target_update_interval": 0}, "target_update_interval must be an integer > 0"),
        ({"buffer_size": 0}, "buffer_size must be an integer > 0, got 0"),
        ({"learning_starts": -1}, "learning_starts must be an integer >= 0, got -1"),
        ({"policy_frequency": 0}, "policy_frequency must be an integer > 0, got 0"),
        ({"residual_blocks": -1}, "residual_blocks must be an integer >= 0, got -1"),
        ({"net_arch": []}, "net_arch must be a non-empty list of layer widths > 0"),
        ({"net_arch": [256, 0]}, "net_arch must be a non-empty list of layer widths > 0"),
        ({"net_arch": [256, 2.5]}, "(e.g. [256, 256]), got [256, 2.5]"),
        ({"net_arch": 256}, "net_arch must be a non-empty list of layer widths > 0"),
        ({"device": ""}, "device must be a torch device name such as 'auto'"),
        ({"residual_blocks": 2, "net_arch": [64, 32]}, "--residual-blocks needs one hidden"),
    ],
    ids=lambda v: repr(v) if isinstance(v, dict) else "",
)
def test_a_bad_sac_setting_is_one_error_line(bad, says):
    with pytest.raises(UserError) as e:
        SACConfig(**bad)
    assert says in str(e.value) and "\n" not in str(e.value)
    if len(bad) == 1:
        assert str(e.value).startswith(f"bad SACConfig: {next(iter(bad))} must be ")


@pytest.mark.parametrize(
    ("bad", "says"),
    [
        ({"seed": -1}, "seed must be in [0, 2**31), got -1"),
        ({"total_steps": 0}, "total_steps must be an integer > 0, got 0"),
        ({"eval_every": -5}, "eval_every must be an integer > 0, got -5"),
        ({"eval_episodes": 0}, "eval_episodes must be an integer > 0, got 0"),
        ({"snapshot_every": 0}, "snapshot_every must be an integer > 0, got 0"),
        ({"frame_stack": 0}, "frame_stack must be an integer > 0, got 0"),
        ({"max_episode_steps": 0}, "max_episode_steps must be an integer > 0, got 0"),
        ({"beta": float("inf")}, "beta must be a finite number, got inf"),
        ({"gamma_pbrs": 1.5}, "gamma_pbrs must be a number in [0, 1], got 1.5"),
        ({"sac": {"gamma": 0}}, "bad SACConfig: gamma must be a number in (0, 1], got 0"),
    ],
    ids=lambda v: repr(v) if isinstance(v, dict) else "",
)
def test_a_bad_run_setting_is_one_error_line(bad, says):
    kw = {"env_id": ENV, "method": "none", "seed": 0, **bad}
    with pytest.raises(UserError) as e:
        RunConfig(**kw)
    assert says in str(e.value) and "\n" not in str(e.value)


def test_the_defaults_pass_their_own_checks():
    cfg = RunConfig(ENV, "none", 0, beta=2.0, max_episode_steps=10, sac=SACConfig(gamma=1.0))
    assert cfg.sac.gamma == 1.0 and cfg.beta == 2.0


@pytest.mark.parametrize("cls", [SACConfig, RunConfig])
def test_every_field_has_a_doc_and_every_range_is_a_known_kind(cls):
    docs = field_docs(cls)
    assert [f.name for f in dataclasses.fields(cls) if not docs.get(f.name)] == []
    assert set(cls.RANGES) <= {f.name for f in dataclasses.fields(cls)}
    assert set(cls.RANGES.values()) <= set(KINDS)
