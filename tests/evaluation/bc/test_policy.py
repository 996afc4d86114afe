import torch
from torch import nn

from crobo.evaluation.bc.dmc import DMCSuite
from crobo.evaluation.bc.policy import PolicySpec, build_policy


def test_dmc_policy_layout_and_shapes():
    spec = DMCSuite().policy_spec(3 * 384, 6)
    policy = build_policy(spec)
    kinds = [type(m) for m in policy]
    assert kinds == [
        nn.BatchNorm1d,
        nn.Linear,
        nn.ReLU,
        nn.Linear,
        nn.ReLU,
        nn.Linear,
        nn.ReLU,
        nn.Linear,
    ]
    assert policy[0].num_features == 1152 and policy[-1].out_features == 6
    assert [m.out_features for m in policy if isinstance(m, nn.Linear)] == [256, 256, 256, 6]
    assert policy(torch.randn(5, 1152)).shape == (5, 6)


def test_tanh_policy_with_scaled_head():
    torch.manual_seed(0)
    small = build_policy(
        PolicySpec(393, 9, hidden=(256, 256), activation="tanh", last_layer_scale=1e-2)
    )
    torch.manual_seed(0)
    plain = build_policy(PolicySpec(393, 9, hidden=(256, 256), activation="tanh"))
    assert isinstance(small[2], nn.Tanh) and len(small) == 6
    assert torch.allclose(small[-1].weight, plain[-1].weight * 1e-2)
