"""confounded_envs.testing's run records: equal records pass, any difference is named."""

from __future__ import annotations

import pytest
import torch

from confounded_envs.testing import assert_same_run


def test_assert_same_run_names_the_entry_that_differs():
    a = {"eval.csv": "1,2\n", "actor.w": torch.zeros(3), "state": {"timesteps": 10}}
    assert_same_run(a, {**a, "actor.w": torch.zeros(3)})
    with pytest.raises(AssertionError, match="actor.w differs"):
        assert_same_run(a, {**a, "actor.w": torch.tensor([0.0, 0.0, 1e-7])})
    with pytest.raises(AssertionError, match="state differs"):
        assert_same_run(a, {**a, "state": {"timesteps": 11}})
    with pytest.raises(AssertionError, match="eval.csv"):
        assert_same_run(a, {k: v for k, v in a.items() if k != "eval.csv"})
