"""potentials.nets.HeadsMLP: the chunked, transposed no-grad evaluation gives the
whole-batch values of the plain layers."""

from __future__ import annotations

import pytest
import torch

from potentials import nets


@pytest.mark.parametrize("rows", [1, 1024, 1025, 3 * 1024 + 7])
def test_chunked_no_grad_evaluation_equals_the_whole_batch(rows, monkeypatch):
    torch.manual_seed(0)
    net = nets.HeadsMLP(10, 2, 32, 4)
    x = torch.randn(rows, 10)
    with torch.no_grad():
        chunked = net(x)
        chunked_bf16 = net(x, dtype=torch.bfloat16)
        monkeypatch.setattr(nets, "EVAL_CHUNK", 0)
        whole, whole_bf16 = net(x), net(x, dtype=torch.bfloat16)
        monkeypatch.setattr(nets, "TRANSPOSED_OUTPUT", False)
        plain = net(x)  # the output layer as (B, H) @ (H, 1)
    with_grad = net(x)  # the training path never chunks nor transposes
    assert chunked.shape == whole.shape == (2, rows)
    torch.testing.assert_close(chunked, whole, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(plain, whole, rtol=1e-6, atol=1e-6)
    torch.testing.assert_close(chunked_bf16, whole_bf16, rtol=2e-2, atol=2e-2)
    torch.testing.assert_close(with_grad.detach(), whole, rtol=1e-5, atol=1e-5)
    assert with_grad.requires_grad
