"""The crobo policy: a frozen crobo encoder per camera and the paper's BC head.

    x = [f(cam_1), ..., f(cam_C), observation.state]   # (B, C*D + S); f: [CLS] or mean patch
    action = MLP(BatchNorm1d(x))                       # (B, A), MSE against the dataset's action

Images: LeRobot hands float (B, 3, H, W) in [0, 1] (lerobot-train divides uint8 frames by 255
before the preprocessor); crobo's `FrozenEncoder.preprocess` takes that as RGB in [0, 1], and
uint8 (B, H, W, 3) or (B, 3, H, W) too, then resizes, centre-crops and normalises with ImageNet
mean/std. The encoder runs once per camera per step, without gradients, in eval mode.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from lerobot.configs.types import FeatureType
from lerobot.policies.pretrained import PreTrainedPolicy
from lerobot.utils.constants import ACTION
from torch import Tensor

from crobo.encoders import FrozenEncoder, load_encoder
from crobo.evaluation.bc.policy import PolicySpec, build_policy

from .configuration_crobo import CroboConfig


class CroboPolicy(PreTrainedPolicy):
    """LeRobot policy `crobo`. Its saved weights hold the encoder's too, so a loaded policy
    uses the encoder it was trained with; the spec must still resolve at load time (it builds
    the architecture and the preprocessing).

    Args:
        config: the policy's configuration (features are filled in by lerobot's make_policy).
    """

    config_class = CroboConfig
    name = "crobo"

    def __init__(self, config: CroboConfig, **kwargs):
        super().__init__(config)
        config.validate_features()
        self.config = config
        self.encoder: FrozenEncoder = load_encoder(config.encoder, resolution=config.resolution)
        self.camera_keys = sorted(config.image_features)
        # robot / environment state vectors, in the order of the config's input features
        self.vector_keys = [
            key
            for key, ft in config.input_features.items()
            if ft.type in (FeatureType.STATE, FeatureType.ENV)
        ]
        for key in self.vector_keys:
            shape = tuple(config.input_features[key].shape)
            if len(shape) != 1:
                raise ValueError(f"input feature '{key}' has shape {shape}; expected (S,)")
        state_dim = sum(config.input_features[k].shape[0] for k in self.vector_keys)
        in_dim = len(self.camera_keys) * self.encoder.embed_dim + state_dim
        act_dim = config.action_feature.shape[0]
        self.head = build_policy(
            PolicySpec(
                in_dim,
                act_dim,
                hidden=tuple(config.hidden_dims),
                activation=config.activation,
                last_layer_scale=config.last_layer_scale,
            )
        )

    def get_optim_params(self) -> dict:
        return self.head.parameters()  # the encoder is frozen

    def reset(self) -> None:
        pass  # no action queue or observation history

    @torch.no_grad()
    def image_features(self, images: Tensor) -> Tensor:
        """(B, 3, H, W) float in [0, 1] or uint8 (B, H, W, 3) -> (B, D)."""
        if self.config.pooling == "cls":
            return self.encoder(images)  # (B, D)
        tokens = self.encoder.vit.forward_features(self.encoder.preprocess(images))  # (B, 1+N, D)
        return tokens[:, 1:].mean(dim=1).float()  # (B, D)

    def inputs(self, batch: dict[str, Tensor]) -> Tensor:
        """The head's input: every camera's features, then the state vectors. (B, I)"""
        parts = [self.image_features(batch[key]) for key in self.camera_keys]  # C x (B, D)
        parts += [batch[key].float() for key in self.vector_keys]  # (B, S) each
        return torch.cat(parts, dim=1)  # (B, C*D + S)

    def forward(self, batch: dict[str, Tensor], reduction: str = "mean") -> tuple[Tensor, dict]:
        """MSE between the predicted and the dataset's (normalised) action; reduction="none"
        gives one loss per sample (lerobot-train's sample weighting)."""
        pred = self.head(self.inputs(batch))  # (B, A)
        target = batch[ACTION]
        if target.ndim == 3:  # (B, 1, A) when a caller asks for a one-step chunk
            target = target[:, 0]
        per_sample = F.mse_loss(pred, target, reduction="none").mean(dim=1)  # (B,)
        if reduction == "none":
            return per_sample, {}
        return per_sample.mean(), {}

    @torch.no_grad()
    def predict_action_chunk(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        return self.select_action(batch)[:, None]  # (B, 1, A)

    @torch.no_grad()
    def select_action(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        """(B, A) normalised actions for one observation; the postprocessor unnormalises. Call it
        in eval mode (from_pretrained leaves the policy there), so the BatchNorm uses its
        running statistics."""
        return self.head(self.inputs(batch))
