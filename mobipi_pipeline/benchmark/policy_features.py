"""The policy's own image encoder as a dense feature extractor (the "policy encoder instead of DINO" ablation):
the last ResNet stage's feature map as patch tokens, their mean as the global token, same ``tokens`` interface
as ``features.dense.DenseDino``. Another library's policy (robomimic, LeRobot) runs its own encoder's backbone
(ResNet-18 conv stages by default) in its server, after its own test-time crop and normalisation
(``policies/peer_policy.py``)."""

from __future__ import annotations

import torch

from mobipi_pipeline.policies.encoder import crop_images, resize_uint8


def policy_features(policy, camera: str | None = None):
    """The encoder features of a loaded policy: the project's own, or another library's (robomimic, LeRobot)."""
    if getattr(policy, "peer", None):
        return PeerEncoderFeatures(policy, camera)
    return PolicyEncoderFeatures(policy, camera)


def _check_size(input_size, own: int) -> None:
    if input_size is not None and input_size != own:
        raise ValueError(f"the policy encoder takes {own} px images, not the {input_size} px asked "
                         f"for: score with a bank built from this encoder")


class PolicyEncoderFeatures:
    def __init__(self, policy, camera: str | None = None, batch_size: int = 64):
        self.policy = policy.eval()
        self.camera = camera or policy.cameras[0]
        self.trunk = policy.encoder.cams[self.camera]
        self.cfg = policy.cfg.encoder
        self.device = next(policy.parameters()).device
        self.batch_size = batch_size
        self.input_size = int(self.cfg.image_size)  # what a bank built with it records (``FeatureBank``)
        self.channels = int(self.trunk.pool.proj.in_channels)

    @torch.no_grad()
    def tokens(self, images, input_size: int | None = None) -> torch.Tensor:
        """(B, 1 + h*w, C) at the policy's own image size; ``input_size`` (the scorer passes its bank's) must be
        that size: this encoder has no other."""
        _check_size(input_size, self.input_size)
        out = []
        for i in range(0, len(images), self.batch_size):
            x = torch.as_tensor(images[i:i + self.batch_size]).to(self.device)  # numpy, or the splat's GPU tensor
            if x.shape[1] != self.cfg.image_size:
                x = resize_uint8(x, self.cfg.image_size)
            f = self.trunk.layers(self.trunk.stem(crop_images(x, self.cfg.crop_size, train=False)))  # (B, C, h, w)
            tok = f.flatten(2).transpose(1, 2)                                                   # (B, h*w, C)
            out.append(torch.cat([tok.mean(1, keepdim=True), tok], 1).float().cpu())
        return torch.cat(out)


class PeerEncoderFeatures:
    def __init__(self, policy, camera: str | None = None, batch_size: int = 64):
        self.policy = policy
        self.camera = camera or policy.cameras[0]
        self.batch_size = batch_size
        self.input_size = int(policy.meta["camera_size"])
        channels = policy.server_info()["encoder_channels"]
        if self.camera not in channels:
            raise ValueError(f"{policy.peer} policy {policy.path.name} has no convolutional encoder for camera "
                             f"{self.camera}")
        self.channels = int(channels[self.camera])

    @torch.no_grad()
    def tokens(self, images, input_size: int | None = None) -> torch.Tensor:
        _check_size(input_size, self.input_size)
        out = []
        for i in range(0, len(images), self.batch_size):
            x = torch.as_tensor(images[i:i + self.batch_size])
            if x.shape[1] != self.input_size:
                x = resize_uint8(x, self.input_size)
            out.append(torch.as_tensor(self.policy.tokens(self.camera, x.cpu().numpy())))
        return torch.cat(out)
