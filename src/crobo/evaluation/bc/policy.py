"""BatchNorm + MLP policies of the two BC protocols.

    dmc:     BatchNorm1d(I) -> 3 x (Linear 256 -> ReLU) -> Linear A
    kitchen: BatchNorm1d(I) -> 2 x (Linear 256 -> tanh) -> Linear A, last layer x 1e-2 at init
No output squashing; the environments clip actions.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from crobo.errors import ConfigError

ACTIVATIONS = {"relu": nn.ReLU, "tanh": nn.Tanh}


@dataclass(frozen=True)
class PolicySpec:
    """Architecture of a BN-MLP policy (everything needed to rebuild it in a worker process)."""

    in_dim: int
    act_dim: int
    hidden: tuple[int, ...] = (256, 256, 256)
    activation: str = "relu"
    last_layer_scale: float = 1.0


def build_policy(spec: PolicySpec) -> nn.Sequential:
    """(B, I) -> (B, A): BatchNorm1d on the input, hidden Linear + activation layers, a linear
    head."""
    if spec.activation not in ACTIVATIONS:
        raise ConfigError(
            f"unknown policy activation '{spec.activation}'. Valid: {', '.join(ACTIVATIONS)}"
        )
    layers: list[nn.Module] = [nn.BatchNorm1d(spec.in_dim)]
    width = spec.in_dim
    for h in spec.hidden:
        layers += [nn.Linear(width, h), ACTIVATIONS[spec.activation]()]
        width = h
    head = nn.Linear(width, spec.act_dim)
    with torch.no_grad():
        head.weight.mul_(spec.last_layer_scale)
        head.bias.mul_(spec.last_layer_scale)
    layers.append(head)
    return nn.Sequential(*layers)
