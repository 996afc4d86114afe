"""`--policy.type=crobo`: a LeRobot policy on the features of a frozen crobo encoder.

    lerobot-train --policy.type=crobo --policy.encoder=runs/demo/pretrain \
        --dataset.repo_id=ORG/NAME --policy.push_to_hub=false

Image normalisation: crobo's encoder resizes, centre-crops and applies ImageNet mean/std itself
(`crobo.encoders.FrozenEncoder.preprocess`), so VISUAL must stay IDENTITY here, or the images
would be normalised twice. STATE is IDENTITY too: the head's BatchNorm1d is the paper's input
normalisation. ACTION is MEAN_STD: robot actions (joint angles in degrees, gripper widths) are
not in the [-1, 1] of the simulated suites the paper's MSE was tuned on.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.configs import NormalizationMode, PreTrainedConfig
from lerobot.configs.types import FeatureType
from lerobot.optim import AdamConfig

POOLINGS = ("cls", "mean")  # [CLS] after the final norm, or the mean of the patch tokens
ACTIVATIONS = ("relu", "tanh")  # crobo.evaluation.bc.policy.ACTIVATIONS


@PreTrainedConfig.register_subclass("crobo")
@dataclass
class CroboConfig(PreTrainedConfig):
    """Frozen crobo encoder per camera -> BatchNorm1d -> MLP -> one action.

    Defaults are the Franka Kitchen protocol's BC head (the one of the paper's two that takes the
    robot state): 2 x (Linear 256 -> tanh), last layer x 1e-2 at init, Adam 1e-3.

    Args:
        encoder: a crobo spec for `crobo.load_encoder`: a run folder, .pt, .safetensors,
            local-dir:PATH, hf-hub:ORG/NAME[@REVISION], a DINOv2 / MAE / ToBo file, or
            random:<size>[-<blocks>][/<patch>@<side>][:<seed>] (random:tiny for tests).
        resolution: side of the crop the ViT sees; None: the encoder's own (see load_encoder).
        pooling: "cls" ([CLS] after the final norm, as in the paper) or "mean" (mean of the patch
            tokens after the final norm).
        hidden_dims: widths of the MLP's hidden layers.
        activation: "relu" or "tanh".
        last_layer_scale: the action layer's initial weights and bias are scaled by this.
    """

    n_obs_steps: int = 1
    normalization_mapping: dict[str, NormalizationMode] = field(
        default_factory=lambda: {
            "VISUAL": NormalizationMode.IDENTITY,
            "STATE": NormalizationMode.IDENTITY,
            "ACTION": NormalizationMode.MEAN_STD,
        }
    )
    encoder: str = "random:tiny"
    resolution: int | None = None
    pooling: str = "cls"
    hidden_dims: list[int] = field(default_factory=lambda: [256, 256])
    activation: str = "tanh"
    last_layer_scale: float = 1e-2
    optimizer_lr: float = 1e-3
    optimizer_weight_decay: float = 0.0

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.pooling not in POOLINGS:
            raise ValueError(f"policy.pooling='{self.pooling}'; valid: {', '.join(POOLINGS)}")
        if self.activation not in ACTIVATIONS:
            raise ValueError(
                f"policy.activation='{self.activation}'; valid: {', '.join(ACTIVATIONS)}"
            )
        if self.n_obs_steps != 1:
            raise ValueError(f"policy.n_obs_steps={self.n_obs_steps}; the BC head takes one frame")
        visual = NormalizationMode(self.normalization_mapping.get("VISUAL", "IDENTITY"))
        if visual is not NormalizationMode.IDENTITY:
            raise ValueError(
                f"policy.normalization_mapping VISUAL={visual.value}: crobo's encoder applies "
                "ImageNet mean/std itself, so images would be normalised twice; keep "
                "VISUAL=IDENTITY"
            )

    def get_optimizer_preset(self) -> AdamConfig:
        return AdamConfig(lr=self.optimizer_lr, weight_decay=self.optimizer_weight_decay)

    def get_scheduler_preset(self) -> None:
        return None

    def validate_features(self) -> None:
        if not self.image_features:
            raise ValueError(
                "the crobo policy needs at least one camera (a VISUAL feature such as "
                "observation.images.<name>) among the inputs"
            )
        if self.action_feature is None:
            raise ValueError("the crobo policy needs an 'action' output feature")
        for key, ft in self.input_features.items():
            if ft.type is FeatureType.STATE and key != "observation.state":
                raise ValueError(f"state feature '{key}': only observation.state is read")

    @property
    def observation_delta_indices(self) -> None:
        return None

    @property
    def action_delta_indices(self) -> None:
        return None  # one action per frame, no chunk

    @property
    def reward_delta_indices(self) -> None:
        return None
