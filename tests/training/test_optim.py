import pytest
import torch

from crobo.config import OptimConfig
from crobo.training.optim import build_optimizer, lr_at, param_groups


def test_warmup_then_cosine():
    peak, W, T = 1e-3, 10, 110
    assert lr_at(0, peak, W, T) == 0.0
    assert lr_at(5, peak, W, T) == pytest.approx(5e-4)
    assert lr_at(10, peak, W, T) == pytest.approx(peak)
    assert lr_at(60, peak, W, T) == pytest.approx(peak / 2)
    assert lr_at(110, peak, W, T, min_lr=1e-5) == pytest.approx(1e-5)
    vals = [lr_at(s, peak, W, T) for s in range(10, 111)]
    assert all(a >= b for a, b in zip(vals, vals[1:]))


def test_no_decay_on_biases_and_norms():
    model = torch.nn.Sequential(torch.nn.Linear(4, 4), torch.nn.LayerNorm(4))
    decay, no_decay = param_groups(model, 0.05)
    assert decay["weight_decay"] == 0.05 and len(decay["params"]) == 1
    assert no_decay["weight_decay"] == 0.0 and len(no_decay["params"]) == 3
    opt = build_optimizer(model, OptimConfig(global_batch=512))
    assert opt.param_groups[0]["lr"] == pytest.approx(3e-4) and opt.defaults["betas"] == (0.9, 0.95)
