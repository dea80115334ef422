"""The actor-critic network (paper IV-D; the authors' code's ``ActorCritic``, code notes 'Network').

The network only computes: no loss, no optimiser, no sampling (those are :mod:`mapper_pbt.learning.learner`'s).

    image [B, 3, V, V] -> 6 x (conv 3x3, pad 1 -> ReLU) with max-pools after ``pool_after``
                       -> flatten -> FC image_fc -> ReLU                     \
    vector [B, 3]      -> FC vector_fc -> ReLU                                 -> concat
                       -> shared FCs (shared_fc, ReLU each)
                       -> policy head: FC head_hidden -> ReLU -> FC num_actions (logits)
                       -> value head:  FC head_hidden -> ReLU -> FC 1

With the defaults and a 15 x 15 view this has 118,698 parameters: the authors' ~115k plus the second
shared FC layer the paper describes ("two shared fully connected layers") and the code lacks (+4,160).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from torch import nn

from ..config import ModelConfig
from ..errors import MapperError
from ..world.actions import NUM_ACTIONS


class ModelError(MapperError, ValueError):
    """The network cannot be built for the requested shapes."""


class ActorCritic(nn.Module):
    """Image + waypoint-vector actor-critic; ``forward(image, vector) -> (logits [B, A], value [B])``.

    Works for any square or rectangular view: the flattened feature size is measured by a dummy forward
    pass. A max-pool whose kernel is larger than the feature map it gets (views of radius < 7 with the
    default pools) shrinks its kernel to the map's side, so every view radius the config allows builds;
    the default 15 x 15 view is unaffected.

    Initialisation (a choice; the authors' code uses PyTorch's defaults): orthogonal weights with gain
    sqrt(2) in hidden layers, 0.01 on the policy output so the first policy is close to uniform (maximal
    exploration; entropy near log 9), 1.0 on the value output; zero biases.
    """

    def __init__(
        self,
        model_cfg: ModelConfig,
        image_shape: Sequence[int] = (3, 15, 15),
        vector_dim: int = 3,
        num_actions: int = NUM_ACTIONS,
    ) -> None:
        super().__init__()
        if len(image_shape) != 3 or min(image_shape) < 1:
            raise ModelError(f"image_shape = {tuple(image_shape)!r}: expected (channels, height, width) >= 1")
        if vector_dim < 1 or num_actions < 1:
            raise ModelError(f"vector_dim = {vector_dim}, num_actions = {num_actions}: expected >= 1")
        self.image_shape = tuple(int(s) for s in image_shape)
        self.vector_dim = int(vector_dim)
        self.num_actions = int(num_actions)
        self.mask_blocked_moves = bool(model_cfg.mask_blocked_moves)
        self.mask_occupied_moves = bool(model_cfg.mask_occupied_moves)
        for name in ("mask_blocked_moves", "mask_occupied_moves"):
            if getattr(self, name) and (self.num_actions != NUM_ACTIONS or min(self.image_shape[1:]) < 3):
                raise ModelError(f"model.{name} = true needs the {NUM_ACTIONS} grid actions and a view of at "
                                 f"least 3 x 3; got {self.num_actions} actions, image {self.image_shape}")
        # not parameters and not in the state dict: weights of masked and unmasked networks are interchangeable
        self.register_buffer("move_selector", blocked_move_selector(), persistent=False)
        self.register_buffer("entered_selector", entered_cell_selector(), persistent=False)

        layers: list[nn.Module] = []
        in_channels = self.image_shape[0]
        height, width = self.image_shape[1], self.image_shape[2]
        pools = dict(zip(model_cfg.pool_after, model_cfg.pool_strides, strict=True))
        for index, out_channels in enumerate(model_cfg.conv_channels):
            layers.append(nn.Conv2d(in_channels, out_channels, kernel_size=3, padding=1))
            if model_cfg.activation == "relu":
                layers.append(nn.ReLU(inplace=True))
            if index in pools:
                # A kernel larger than the map would make max_pool2d fail on small views; shrink it.
                kernel = (min(model_cfg.pool_kernel, height), min(model_cfg.pool_kernel, width))
                stride = pools[index]
                layers.append(nn.MaxPool2d(kernel_size=kernel, stride=stride))
                height = (height - kernel[0]) // stride + 1
                width = (width - kernel[1]) // stride + 1
            in_channels = out_channels
        self.conv = nn.Sequential(*layers)

        with torch.no_grad():
            flat = int(self.conv(torch.zeros(1, *self.image_shape)).flatten(1).shape[1])
        self.flat_features = flat

        self.image_fc = nn.Sequential(nn.Linear(flat, model_cfg.image_fc), nn.ReLU(inplace=True))
        self.vector_fc = nn.Sequential(nn.Linear(self.vector_dim, model_cfg.vector_fc), nn.ReLU(inplace=True))
        shared: list[nn.Module] = []
        width_in = model_cfg.image_fc + model_cfg.vector_fc
        for width_out in model_cfg.shared_fc:
            shared += [nn.Linear(width_in, width_out), nn.ReLU(inplace=True)]
            width_in = width_out
        self.shared = nn.Sequential(*shared)
        hidden = model_cfg.head_hidden
        self.policy_head = nn.Sequential(nn.Linear(width_in, hidden), nn.ReLU(inplace=True),
                                         nn.Linear(hidden, num_actions))
        self.value_head = nn.Sequential(nn.Linear(width_in, hidden), nn.ReLU(inplace=True), nn.Linear(hidden, 1))
        self._initialise()

    def _initialise(self) -> None:
        for module in self.modules():
            if isinstance(module, nn.Conv2d | nn.Linear):
                nn.init.orthogonal_(module.weight, gain=float(np.sqrt(2.0)))
                nn.init.zeros_(module.bias)
        nn.init.orthogonal_(self.policy_head[-1].weight, gain=0.01)
        nn.init.orthogonal_(self.value_head[-1].weight, gain=1.0)

    def forward(self, image: torch.Tensor, vector: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``image [B, *image_shape]``, ``vector [B, vector_dim]`` -> ``(logits [B, A], value [B])``."""
        features = self.image_fc(self.conv(image).flatten(1))
        joint = self.shared(torch.cat((features, self.vector_fc(vector)), dim=1))
        logits = self.policy_head(joint)
        if self.mask_blocked_moves or self.mask_occupied_moves:
            logits = logits.masked_fill(self.masked_moves(image), MASKED_LOGIT)
        return logits, self.value_head(joint).squeeze(-1)

    def masked_moves(self, image: torch.Tensor) -> torch.Tensor:
        """``[B, A]`` bool: the moves this network's masks remove (``blocked_moves``, ``occupied_moves``)."""
        if self.mask_blocked_moves and self.mask_occupied_moves:
            return self.blocked_moves(image) | self.occupied_moves(image)
        return self.blocked_moves(image) if self.mask_blocked_moves else self.occupied_moves(image)

    def _around(self, image: torch.Tensor) -> torch.Tensor:
        rows, cols = self.image_shape[1] // 2, self.image_shape[2] // 2
        return image[:, 0, rows - 1:rows + 2, cols - 1:cols + 2].float().reshape(-1, 9)

    def blocked_moves(self, image: torch.Tensor) -> torch.Tensor:
        """``[B, A]`` bool: the moves the image's channel 0 shows blocked by a static obstacle or the map's edge
        (value -1 in the 3 x 3 cells around the agent at the centre; ``blocked_move_selector``)."""
        return ((self._around(image) < -0.5).float() @ self.move_selector.T) > 0.0

    def occupied_moves(self, image: torch.Tensor) -> torch.Tensor:
        """``[B, A]`` bool: the moves into a cell the image's channel 0 shows occupied by another agent (0.5) or a
        dynamic obstacle (0): neither free (1) nor a static obstacle (-1). The centre is the agent itself and
        waiting is never masked (``entered_cell_selector``)."""
        around = self._around(image)
        occupied = ((around > -0.5) & (around < 0.75)).float()
        return (occupied @ self.entered_selector.T) > 0.0


#: A logit no action can come back from (finite, so that log-probabilities and the entropy stay finite in fp32
#: and bf16; exp(-1e4) is 0 in both).
MASKED_LOGIT = -1.0e4


def blocked_move_selector(num_actions: int = NUM_ACTIONS) -> torch.Tensor:
    """``[A, 9]`` float: row a marks the cells of the 3 x 3 neighbourhood (row-major) any of which, if a static
    obstacle, blocks action a: the cell entered and, for a diagonal, the two it passes (no corner cutting,
    the world's rule: ``planners.astar.corners_allow``). Waiting is never blocked."""
    from ..world.actions import ACTION_DELTAS

    selector = torch.zeros(num_actions, 9)
    for action, (dr, dc) in enumerate(ACTION_DELTAS[:num_actions].tolist()):
        if dr == 0 and dc == 0:
            continue
        cells = [(dr, dc)] + ([(dr, 0), (0, dc)] if dr and dc else [])
        for r, c in cells:
            selector[action, (1 + r) * 3 + (1 + c)] = 1.0
    return selector


def entered_cell_selector(num_actions: int = NUM_ACTIONS) -> torch.Tensor:
    """``[A, 9]`` float: row a marks the one cell of the 3 x 3 neighbourhood (row-major) that action a enters.
    Waiting enters none (its row is 0)."""
    from ..world.actions import ACTION_DELTAS

    selector = torch.zeros(num_actions, 9)
    for action, (dr, dc) in enumerate(ACTION_DELTAS[:num_actions].tolist()):
        if dr or dc:
            selector[action, (1 + dr) * 3 + (1 + dc)] = 1.0
    return selector


def count_parameters(model: nn.Module, trainable_only: bool = True) -> int:
    """Number of (trainable, by default) parameters of ``model``."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad or not trainable_only)
