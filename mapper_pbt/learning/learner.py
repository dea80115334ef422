"""The learner side of one population member: batched inference (:class:`Policy`) and n-step A2C
(:class:`A2CLearner`, paper III-B and Algorithm 1's inner loop).

Call sequence of a member (the runner owns the worlds; this module never sees them)::

    learner = A2CLearner(cfg.model, cfg.a2c, cfg.env.observation.image_shape, seed)
    policy = learner.policy                       # shares the learner's network (in-process rollouts)
    # or, in a rollout worker: policy = Policy(cfg.model, image_shape); policy.set_weights(w)
    loop:
        actions, values = policy.act(images, vectors, rng)        # one batched forward, all agents
        ... step the worlds, fill a RolloutBatch of n_steps ...
        stats = learner.update(batch)                             # one Adam step
        weights = learner.get_weights()                           # numpy dict, for remote workers

Imports torch, never ray.
"""

from __future__ import annotations

import copy
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
import torch
import torch.nn.functional as F

from ..config import A2CConfig, ModelConfig
from ..errors import MapperError
from ..world.actions import NUM_ACTIONS
from .chunked import chunked_backward
from .model import ActorCritic
from .returns import episode_segments, nstep_returns

#: The collision penalties a learner can hold apart from the world's (``evolution.explore``), in the order of
#: the world's collision kinds 1..3.
PENALTIES = ("collision_static", "collision_agent", "collision_dynamic")
#: A learner's own hyperparameters: what ``evolution.explore`` perturbs.
HYPERPARAMETERS = ("lr", "entropy_coef", *PENALTIES)


class LearnerError(MapperError, ValueError):
    """A batch or a set of weights does not fit the learner (shape, dtype, keys)."""


@dataclass
class RolloutBatch:
    """``n_steps`` x ``B`` agent-steps of one member, as numpy arrays (T = time, B = agents of all worlds).

    ``dones[t, b]``: no return flows from step t + 1 into step t (agent b reached its goal at t, or its
    episode ended at t and the world was reset). ``active[t, b]``: agent b acted at step t; agents already
    sitting on their goal (and slots this member does not control) are inactive and take no part in any
    loss term. ``bootstrap_*``: the observation after the last step, whose value closes the n-step return
    (its value counts as 0 where ``bootstrap_active`` is False).
    """

    images: np.ndarray  # [T, B, C, H, W] float32
    vectors: np.ndarray  # [T, B, D] float32
    actions: np.ndarray  # [T, B] int64
    rewards: np.ndarray  # [T, B] float32
    dones: np.ndarray  # [T, B] bool
    active: np.ndarray  # [T, B] bool
    bootstrap_images: np.ndarray  # [B, C, H, W] float32
    bootstrap_vectors: np.ndarray  # [B, D] float32
    bootstrap_active: np.ndarray  # [B] bool
    #: [T, B] int8, what blocked agent b at step t (0 none, 1 static, 2 agent, 3 dynamic), or None: lets a
    #: learner whose collision penalties differ from the world's (``evolution.explore``) reshape the reward.
    collisions: np.ndarray | None = None

    #: the fields with a time axis first ([T, B, ...]), and those of the observation after the last step ([B, ...])
    TIME_FIELDS: ClassVar[tuple[str, ...]] = ("images", "vectors", "actions", "rewards", "dones", "active")
    BOOTSTRAP_FIELDS: ClassVar[tuple[str, ...]] = ("bootstrap_images", "bootstrap_vectors", "bootstrap_active")

    @classmethod
    def zeros(cls, length: int, size: int, image_shape: Sequence[int], vector_size: int) -> RolloutBatch:
        """A buffer of ``length`` steps of ``size`` agents, every array zero (collisions included)."""
        image = tuple(image_shape)
        return cls(images=np.zeros((length, size, *image), dtype=np.float32),
                   vectors=np.zeros((length, size, vector_size), dtype=np.float32),
                   actions=np.zeros((length, size), dtype=np.int64),
                   rewards=np.zeros((length, size), dtype=np.float32),
                   dones=np.zeros((length, size), dtype=bool),
                   active=np.zeros((length, size), dtype=bool),
                   bootstrap_images=np.zeros((size, *image), dtype=np.float32),
                   bootstrap_vectors=np.zeros((size, vector_size), dtype=np.float32),
                   bootstrap_active=np.zeros(size, dtype=bool),
                   collisions=np.zeros((length, size), dtype=np.int8))

    @classmethod
    def concat(cls, batches: Sequence[RolloutBatch]) -> RolloutBatch:
        """Several batches side by side along the agent axis; batches of different horizons (whole episodes
        of different lengths) are padded with inactive steps to the longest first (:meth:`padded`). Collision
        codes are kept when every batch has them. One batch is returned as it is."""
        if len(batches) == 1:
            return batches[0]
        horizon = max(b.horizon for b in batches)
        batches = [b.padded(horizon) for b in batches]
        collisions = None
        if all(b.collisions is not None for b in batches):
            collisions = np.concatenate([b.collisions for b in batches], axis=1)
        return cls(**{name: np.concatenate([getattr(b, name) for b in batches], axis=1)
                      for name in cls.TIME_FIELDS},
                   **{name: np.concatenate([getattr(b, name) for b in batches], axis=0)
                      for name in cls.BOOTSTRAP_FIELDS}, collisions=collisions)

    def padded(self, horizon: int) -> RolloutBatch:
        """This batch with inactive steps appended up to ``horizon`` (``a2c.returns = 'monte_carlo'``): an
        inactive step takes part in no loss term and passes no return back (done). Itself when as long."""
        extra = horizon - self.horizon
        if extra == 0:
            return self
        fills = {"images": 0.0, "vectors": 0.0, "actions": 0, "rewards": 0.0, "dones": True, "active": False}

        def pad(array: np.ndarray, fill: Any) -> np.ndarray:
            tail = np.full((extra, *array.shape[1:]), fill, dtype=array.dtype)
            return np.concatenate([array, tail], axis=0)

        return RolloutBatch(**{name: pad(getattr(self, name), fills[name]) for name in self.TIME_FIELDS},
                            **{name: getattr(self, name) for name in self.BOOTSTRAP_FIELDS},
                            collisions=None if self.collisions is None else pad(self.collisions, 0))

    def truncated(self, steps: int) -> RolloutBatch:
        """The first ``steps`` steps (views of this batch's arrays); the bootstrap fields as they are."""
        return RolloutBatch(**{name: getattr(self, name)[:steps] for name in self.TIME_FIELDS},
                            **{name: getattr(self, name) for name in self.BOOTSTRAP_FIELDS},
                            collisions=None if self.collisions is None else self.collisions[:steps])

    def copy(self) -> RolloutBatch:
        """A batch that owns its arrays (a worker's batch is its reusable buffer)."""
        return RolloutBatch(**{name: np.array(getattr(self, name))
                               for name in self.TIME_FIELDS + self.BOOTSTRAP_FIELDS},
                            collisions=None if self.collisions is None else np.array(self.collisions))

    @property
    def nbytes(self) -> int:
        """The bytes of its arrays (what a piece moves between hosts)."""
        arrays = [getattr(self, name) for name in self.TIME_FIELDS + self.BOOTSTRAP_FIELDS] + [self.collisions]
        return int(sum(a.nbytes for a in arrays if a is not None))

    @property
    def horizon(self) -> int:
        return int(self.rewards.shape[0])

    @property
    def batch_size(self) -> int:
        return int(self.rewards.shape[1])

    def validate(self, image_shape: Sequence[int] | None = None, num_actions: int | None = None) -> None:
        """Raise :class:`LearnerError` naming the field, its shape or dtype, and what was expected."""
        if self.rewards.ndim != 2:
            raise LearnerError(f"RolloutBatch.rewards: expected shape [T, B], got {self.rewards.shape}")
        horizon, batch = self.rewards.shape
        channels = tuple(self.images.shape[2:])
        if image_shape is not None and channels != tuple(image_shape):
            raise LearnerError(f"RolloutBatch.images: expected [T, B, {', '.join(map(str, image_shape))}], "
                               f"got {self.images.shape}")
        expected = {
            "images": ((horizon, batch, *channels), np.float32),
            "vectors": ((horizon, batch, *self.vectors.shape[2:]), np.float32),
            "actions": ((horizon, batch), np.int64),
            "rewards": ((horizon, batch), np.float32),
            "dones": ((horizon, batch), np.bool_),
            "active": ((horizon, batch), np.bool_),
            "bootstrap_images": ((batch, *channels), np.float32),
            "bootstrap_vectors": ((batch, *self.vectors.shape[2:]), np.float32),
            "bootstrap_active": ((batch,), np.bool_),
        }
        if self.collisions is not None:
            expected["collisions"] = ((horizon, batch), np.int8)
        for name, (shape, dtype) in expected.items():
            value = getattr(self, name)
            if not isinstance(value, np.ndarray):
                raise LearnerError(f"RolloutBatch.{name}: expected a numpy array, got {type(value).__name__}")
            if value.shape != shape:
                raise LearnerError(f"RolloutBatch.{name}: expected shape {shape}, got {value.shape}")
            if value.dtype != dtype:
                raise LearnerError(f"RolloutBatch.{name}: expected dtype {np.dtype(dtype)}, "
                                   f"got {value.dtype}")
        if self.images.ndim != 5 or self.vectors.ndim != 3:
            raise LearnerError(f"RolloutBatch: images must be [T, B, C, H, W] and vectors [T, B, D], got "
                               f"{self.images.shape} and {self.vectors.shape}")
        if num_actions is not None and self.actions.size:
            low, high = int(self.actions.min()), int(self.actions.max())
            if low < 0 or high >= num_actions:
                raise LearnerError(f"RolloutBatch.actions: values in {low}..{high}, "
                                   f"expected 0..{num_actions - 1}")


def bf16_supported() -> bool:
    """Whether bf16 autocast on this CPU runs natively (AMX tiles or AVX512-BF16 instructions).

    oneDNN also reports bf16 support on plain AVX-512 CPUs, where it emulates bf16: measured on a 2-core
    Skylake Xeon, the batch-16 forward ran at 766 samples/s in emulated bf16 against 1,864 in fp32. There
    the learner keeps fp32.
    """
    try:
        if not torch.amp.is_autocast_available("cpu"):
            return False
        return bool(torch.cpu._is_amx_tile_supported() or torch.cpu._is_avx512_bf16_supported())
    except (AttributeError, RuntimeError):
        return False


def _weights_of(model: torch.nn.Module) -> dict[str, np.ndarray]:
    # Copies in C order: channels_last tensors give strided views, and a view would alias the live weights.
    return {name: np.array(t.detach().cpu().numpy(), order="C", copy=True)
            for name, t in model.state_dict().items()}


def _load_weights(model: torch.nn.Module, weights: Mapping[str, np.ndarray]) -> None:
    own = model.state_dict()
    missing = sorted(set(own) - set(weights))
    unexpected = sorted(set(weights) - set(own))
    if missing or unexpected:
        raise LearnerError(f"weights: missing keys {missing}, unexpected keys {unexpected}")
    for name, value in weights.items():
        if tuple(np.shape(value)) != tuple(own[name].shape):
            raise LearnerError(f"weights[{name!r}]: expected shape {tuple(own[name].shape)}, "
                               f"got {tuple(np.shape(value))}")
    with torch.no_grad():
        for name, tensor in own.items():
            # copy_ keeps the parameter's own memory format (channels_last stays channels_last).
            tensor.copy_(torch.as_tensor(np.asarray(weights[name])))


def _seeded_model(model_cfg: ModelConfig, image_shape: Sequence[int], vector_dim: int, num_actions: int,
                  seed: int) -> ActorCritic:
    # A private RNG stream for the initial weights: the global torch RNG of the process stays untouched.
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        return ActorCritic(model_cfg, image_shape, vector_dim, num_actions)


def _image_tensor(images: np.ndarray, channels_last: bool) -> torch.Tensor:
    tensor = torch.from_numpy(np.ascontiguousarray(images, dtype=np.float32))
    return tensor.contiguous(memory_format=torch.channels_last) if channels_last else tensor


class Policy:
    """Batched inference of one network: ``act`` runs ONE forward for all agents of all worlds.

    Sampling draws from the caller's numpy generator (inverse CDF of the softmax, one uniform draw per
    agent and call), never from torch's global RNG, so a rollout is reproducible from the numpy seed
    alone. Greedy acting draws nothing.

    ``channels_last`` and ``bf16`` (autocast, used only where :func:`bf16_supported`) are speed options;
    on a 1-thread Xeon with AMX, batch 80, bf16 makes the forward about 3x faster. The weights stay fp32.
    """

    def __init__(self, model_cfg: ModelConfig, image_shape: Sequence[int] = (3, 15, 15), vector_dim: int = 3,
                 num_actions: int = NUM_ACTIONS, seed: int = 0, channels_last: bool = True,
                 bf16: bool | str = False) -> None:
        model = _seeded_model(model_cfg, image_shape, vector_dim, num_actions, seed)
        if channels_last:
            model = model.to(memory_format=torch.channels_last)
        self._bind(model.eval(), channels_last, bf16)

    @classmethod
    def from_model(cls, model: ActorCritic, channels_last: bool = False, bf16: bool | str = False) -> Policy:
        """A Policy over an existing network, sharing its parameters (no copy)."""
        policy = cls.__new__(cls)
        policy._bind(model, channels_last, bf16)
        return policy

    def _bind(self, model: ActorCritic, channels_last: bool, bf16: bool | str) -> None:
        self.model = model
        self.channels_last = channels_last
        # The network's device (the learner's GPU for a member with population.member_gpus > 0): inputs go
        # there, outputs come back to the CPU. bf16 autocast is native on a GPU.
        self.device = next(model.parameters()).device
        self.bf16 = bool(bf16) and (self.device.type == "cuda" or bf16_supported())
        self.image_shape = model.image_shape
        self.num_actions = model.num_actions

    def _forward(self, images: np.ndarray, vectors: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if images.ndim != 4 or tuple(images.shape[1:]) != self.image_shape:
            raise LearnerError(f"images: expected [B, {', '.join(map(str, self.image_shape))}], "
                               f"got {images.shape}")
        if vectors.shape != (images.shape[0], self.model.vector_dim):
            raise LearnerError(f"vectors: expected [{images.shape[0]}, {self.model.vector_dim}], "
                               f"got {vectors.shape}")
        with torch.inference_mode(), torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=self.bf16):
            logits, values = self.model(
                _image_tensor(images, self.channels_last).to(self.device),
                torch.from_numpy(np.ascontiguousarray(vectors, dtype=np.float32)).to(self.device))
        return logits.float().cpu().numpy(), values.float().cpu().numpy()

    def probabilities(self, images: np.ndarray, vectors: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(pi(. | o) [B, A] float64, values [B] float32)``."""
        logits, values = self._forward(images, vectors)
        return _softmax(logits.astype(np.float64)), values

    def act(self, images: np.ndarray, vectors: np.ndarray, rng: np.random.Generator,
            greedy: bool = False, rows: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``images [B, C, H, W] float32``, ``vectors [B, D] float32`` -> ``(actions int64 [B], values
        float32 [B])``. Stochastic acting consumes exactly B draws ``rng.random(B)``; greedy takes the
        argmax (ties: lowest action) and draws nothing.

        ``rows`` (bool [B]): only these agents need an action (the others rest on their goal, and the world
        ignores what they are given): the forward runs over these rows alone, the others get action 0 and
        value 0. The draws are the same B, so the acting rows' actions are those of a call without ``rows``
        (equal up to the rounding of a smaller batch)."""
        if rows is not None:
            rows = np.asarray(rows, dtype=bool)
            if rows.shape != (images.shape[0],):
                raise LearnerError(f"rows: expected a bool mask of shape ({images.shape[0]},), got {rows.shape}")
            if not rows.all():
                return self._act_rows(images, vectors, rng, greedy, np.flatnonzero(rows))
        logits, values = self._forward(images, vectors)
        if greedy:
            return logits.argmax(axis=1).astype(np.int64), values
        return self._sample(logits, rng.random(logits.shape[0])), values

    def _act_rows(self, images: np.ndarray, vectors: np.ndarray, rng: np.random.Generator, greedy: bool,
                  index: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        size = images.shape[0]
        draws = None if greedy else rng.random(size)
        actions = np.zeros(size, dtype=np.int64)
        values = np.zeros(size, dtype=np.float32)
        if index.size:
            logits, values[index] = self._forward(images[index], vectors[index])
            actions[index] = logits.argmax(axis=1) if greedy else self._sample(logits, draws[index])
        return actions, values

    def _sample(self, logits: np.ndarray, draws: np.ndarray) -> np.ndarray:
        cdf = np.cumsum(_softmax(logits.astype(np.float64)), axis=1)
        threshold = draws * cdf[:, -1]
        # The first action whose cumulative probability exceeds the draw; zero-probability ones are skipped.
        actions = np.minimum((cdf <= threshold[:, None]).sum(axis=1), self.num_actions - 1)
        return actions.astype(np.int64)

    def get_weights(self) -> dict[str, np.ndarray]:
        """The network's state as ``{name: C-ordered numpy copy}`` (cheap through Ray's object store)."""
        return _weights_of(self.model)

    def set_weights(self, weights: Mapping[str, np.ndarray]) -> None:
        """Load weights from :meth:`get_weights` of a Policy or A2CLearner with the same config."""
        _load_weights(self.model, weights)


def _softmax(logits: np.ndarray) -> np.ndarray:
    shifted = np.exp(logits - logits.max(axis=1, keepdims=True))
    return shifted / shifted.sum(axis=1, keepdims=True)


class A2CLearner:
    """n-step advantage actor-critic with one Adam optimiser (lr = ``a2c_cfg.lr``).

    Loss over the active samples S of a batch (|S| = ``samples``)::

        R      = n-step return, bootstrapped with V(bootstrap observation)   (numpy, no gradient)
        A      = R - V(o)                        (detached: the policy term does not train the critic)
        loss   = mean_S(-log pi(a | o) * A) + value_coef * mean_S((R - V(o))^2) - entropy_coef * mean_S(H)

    (``a2c.entropy_reduction = 'episode_sum'``, the authors' code: the last term is entropy_coef x sum_S(H) / the
    number of agent trajectories in the batch, :func:`episode_segments`.)

    The value term is the squared error (R - V)^2 with the gradient flowing into V (the authors' code
    writes it as mean(A^2); with A not detached the two are the same). Returns flow from step t + 1 into
    step t only when ``not dones[t]`` and step t + 1 is active (``bootstrap_active`` for the last step),
    and inactive steps contribute no reward: an inactive sample can change nothing.

    ``bf16``: forward under ``torch.autocast('cpu', torch.bfloat16)`` where :func:`bf16_supported`, else
    fp32 (``self.bf16`` says which is in use; ``self.bf16_fallback`` that the config asked and the CPU
    could not). Losses are computed in fp32 from the bf16 outputs. ``channels_last``: network and image
    batches in ``torch.channels_last`` memory format.
    """

    def __init__(self, model_cfg: ModelConfig, a2c_cfg: A2CConfig, image_shape: Sequence[int] = (3, 15, 15),
                 seed: int = 0, vector_dim: int = 3, num_actions: int = NUM_ACTIONS, device: str = "cpu",
                 world_penalties: Sequence[float] | None = None) -> None:
        self.model_cfg = model_cfg
        self.a2c_cfg = a2c_cfg
        #: The collision penalties (static, agent, dynamic) of the world's reward, and this learner's own
        #: hyperparameters (:data:`HYPERPARAMETERS`): the config's values until ``evolution.explore`` moves them.
        self.world_penalties = np.asarray(world_penalties if world_penalties is not None else (0.0, 0.0, 0.0),
                                          dtype=np.float64)
        self.hyperparameters = {"lr": float(a2c_cfg.lr), "entropy_coef": float(a2c_cfg.entropy_coef),
                                **dict(zip(PENALTIES, map(float, self.world_penalties), strict=True))}
        self.channels_last = a2c_cfg.channels_last
        self.device = torch.device(device)
        if self.device.type == "cuda" and not torch.cuda.is_available():
            raise LearnerError(f"device = {device!r}: this process sees no GPU (torch {torch.__version__}, "
                               f"CUDA build: {torch.version.cuda is not None}); expected a CUDA build of torch on "
                               "a node with a GPU, or population.member_gpus 0")
        self.bf16 = bool(a2c_cfg.bf16) and (self.device.type == "cuda" or bf16_supported())
        self.bf16_fallback = a2c_cfg.bf16 is True and not self.bf16
        # Initial weights drawn on the CPU (the same seeded network whatever the device), then moved.
        model = _seeded_model(model_cfg, image_shape, vector_dim, num_actions, seed).to(self.device)
        self.model = model.to(memory_format=torch.channels_last) if self.channels_last else model
        self.image_shape = self.model.image_shape
        self.num_actions = self.model.num_actions
        self.optimizer = self._new_optimizer()
        self.updates = 0
        self.policy = Policy.from_model(self.model, self.channels_last, self.bf16)

    def _new_optimizer(self) -> torch.optim.Adam:
        return torch.optim.Adam(self.model.parameters(), lr=self.hyperparameters["lr"])

    def set_hyperparameters(self, values: Mapping[str, float]) -> None:
        """Take these of :data:`HYPERPARAMETERS` (the others stay): the learning rate goes into Adam's
        parameter groups (its moments stay), the entropy weight into the loss, the collision penalties into
        the reward this learner learns from (the world's reward and every reported return stay the config's)."""
        unknown = sorted(set(values) - set(HYPERPARAMETERS))
        if unknown:
            raise LearnerError(f"hyperparameters {unknown}: unknown; expected some of {', '.join(HYPERPARAMETERS)}")
        for name, value in values.items():
            if not np.isfinite(value):
                raise LearnerError(f"hyperparameters[{name!r}] = {value!r}: expected a finite number")
        self.hyperparameters.update({name: float(value) for name, value in values.items()})
        for group in self.optimizer.param_groups:
            group["lr"] = self.hyperparameters["lr"]

    @property
    def reward_offsets(self) -> np.ndarray:
        """Per collision kind (static, agent, dynamic): this learner's penalty minus the world's."""
        return np.array([self.hyperparameters[name] for name in PENALTIES]) - self.world_penalties

    def _autocast(self) -> torch.autocast:
        return torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=self.bf16)

    def _tensor(self, array: np.ndarray) -> torch.Tensor:
        return torch.from_numpy(array).to(self.device)

    def _bootstrap_values(self, batch: RolloutBatch) -> np.ndarray:
        values = np.zeros(batch.batch_size, dtype=np.float64)
        rows = np.flatnonzero(batch.bootstrap_active)
        if rows.size:
            with torch.no_grad(), self._autocast():
                _, bootstrap = self.model(
                    _image_tensor(batch.bootstrap_images[rows], self.channels_last).to(self.device),
                    self._tensor(batch.bootstrap_vectors[rows]))
            values[rows] = bootstrap.float().cpu().numpy()
        return values

    def compute_returns(self, batch: RolloutBatch) -> np.ndarray:
        """The n-step returns [T, B] (float64) that :meth:`update` regresses on; see the class docstring."""
        next_active = np.concatenate((batch.active[1:], batch.bootstrap_active[None]), axis=0)
        rewards = np.where(batch.active, batch.rewards, 0.0)
        offsets = self.reward_offsets
        if batch.collisions is not None and np.any(offsets != 0.0):
            kinds = batch.collisions.astype(np.int64)
            shaped = np.where(kinds > 0, np.concatenate(([0.0], offsets))[kinds], 0.0)
            rewards = rewards + np.where(batch.active, shaped, 0.0)
        rewards = rewards * self.a2c_cfg.reward_scale
        return nstep_returns(rewards, batch.dones | ~next_active, self._bootstrap_values(batch),
                             self.a2c_cfg.gamma)

    @property
    def critic_warmup(self) -> bool:
        """Whether the next update trains the value head alone (``a2c.critic_warmup_updates``)."""
        return self.updates < self.a2c_cfg.critic_warmup_updates

    def _outputs(self, images: np.ndarray, vectors: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        """The network's logits and values (fp32, with graph) for these samples, under the learner's autocast."""
        with self._autocast():
            logits, values = self.model(_image_tensor(images, self.channels_last).to(self.device),
                                        self._tensor(vectors))
        return logits.float(), values.float()

    def _active_samples(self, batch: RolloutBatch) -> tuple[np.ndarray, np.ndarray, torch.Tensor, torch.Tensor]:
        """The batch's active samples, flattened: images and vectors (numpy), actions and return targets (tensors)."""
        returns = self.compute_returns(batch)
        flat = np.flatnonzero(batch.active.reshape(-1))
        images = batch.images.reshape(-1, *batch.images.shape[2:])[flat]
        vectors = batch.vectors.reshape(-1, batch.vectors.shape[2])[flat]
        actions = self._tensor(batch.actions.reshape(-1)[flat])
        target = self._tensor(returns.reshape(-1)[flat].astype(np.float32))
        return images, vectors, actions, target

    def losses(self, batch: RolloutBatch, critic_only: bool = False) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """The total loss (with graph) and its detached terms; exposed for tests. Needs >= 1 active sample.
        ``critic_only``: the loss is the value term alone, unweighted (the critic warm-up)."""
        images, vectors, actions, target = self._active_samples(batch)
        logits, values = self._outputs(images, vectors)
        log_probs = F.log_softmax(logits, dim=1)
        entropies = -(log_probs.exp() * log_probs).sum(dim=1)
        entropy = entropies.mean()
        if self.a2c_cfg.entropy_reduction == "episode_sum":
            entropy_bonus = entropies.sum() / episode_segments(batch.active, batch.dones)
        else:
            entropy_bonus = entropy
        advantage = (target - values).detach()
        if self.a2c_cfg.normalize_advantage and advantage.numel() > 1:
            advantage = (advantage - advantage.mean()) / (advantage.std() + 1e-8)
        policy_loss = -(log_probs.gather(1, actions[:, None]).squeeze(1) * advantage).mean()
        value_loss = (target - values).pow(2).mean()
        if critic_only:
            loss = value_loss
        else:
            loss = (policy_loss + self.a2c_cfg.value_coef * value_loss
                    - self.hyperparameters["entropy_coef"] * entropy_bonus)
        terms = {"policy_loss": policy_loss, "value_loss": value_loss, "entropy": entropy,
                 "return_mean": target.mean(), "value_mean": values.mean()}
        return loss, {k: v.detach() for k, v in terms.items()}

    def _chunked_backward(self, batch: RolloutBatch, chunk: int, critic_only: bool) -> dict[str, torch.Tensor]:
        """The backward of :meth:`losses` in chunks of ``a2c.update_chunk`` samples (:mod:`.chunked`)."""
        images, vectors, actions, target = self._active_samples(batch)
        per_episode = self.a2c_cfg.entropy_reduction == "episode_sum"
        bonus_count = episode_segments(batch.active, batch.dones) if per_episode else len(target)
        self.optimizer.zero_grad(set_to_none=True)
        return chunked_backward(lambda part: self._outputs(images[part], vectors[part]), actions, target, chunk,
                                standardise=self.a2c_cfg.normalize_advantage, bonus_count=bonus_count,
                                value_coef=self.a2c_cfg.value_coef, entropy_coef=self.hyperparameters["entropy_coef"],
                                critic_only=critic_only)

    def update(self, batch: RolloutBatch) -> dict[str, Any]:
        """One Adam step on ``batch``; returns ``policy_loss, value_loss, entropy, grad_norm`` (before
        clipping), ``samples`` (active agent-steps), ``samples_per_s``, plus ``return_mean, value_mean,
        update_s, skipped``, named as the ``updates`` results table's columns (floats; ``samples`` int,
        ``skipped`` bool). A batch without active samples, or whose gradient is not finite, leaves the
        weights and optimiser untouched (``skipped`` True)."""
        start = time.perf_counter()
        batch.validate(self.image_shape, self.num_actions)
        samples = int(batch.active.sum())
        if samples == 0:
            return self._stats({}, float("nan"), 0, start, skipped=True)
        self.model.train()
        warmup = self.critic_warmup
        chunk = self.a2c_cfg.update_chunk
        if chunk is not None and samples > chunk:
            terms = self._chunked_backward(batch, chunk, critic_only=warmup)
        else:
            loss, terms = self.losses(batch, critic_only=warmup)
            self.optimizer.zero_grad(set_to_none=True)
            loss.backward()
        if warmup:  # the value head alone: Adam leaves a parameter without a gradient (and its moments) as is
            critic = {id(p) for p in self.model.value_head.parameters()}
            for parameter in self.model.parameters():
                if id(parameter) not in critic:
                    parameter.grad = None
        parameters = [p for p in self.model.parameters() if p.grad is not None]
        if self.a2c_cfg.max_grad_norm is not None:
            grad_norm = torch.nn.utils.clip_grad_norm_(parameters, self.a2c_cfg.max_grad_norm)
        else:
            grad_norm = torch.nn.utils.get_total_norm([p.grad for p in parameters])
        grad_norm = float(grad_norm)
        skipped = not np.isfinite(grad_norm)
        if skipped:
            self.optimizer.zero_grad(set_to_none=True)
        else:
            self.optimizer.step()
            self.updates += 1
        return self._stats(terms, grad_norm, samples, start, skipped)

    @staticmethod
    def _stats(terms: Mapping[str, torch.Tensor], grad_norm: float, samples: int, start: float,
               skipped: bool) -> dict[str, Any]:
        elapsed = time.perf_counter() - start
        nan = float("nan")
        stats = {name: float(terms[name]) if name in terms else nan
                 for name in ("policy_loss", "value_loss", "entropy", "return_mean", "value_mean")}
        stats.update(grad_norm=grad_norm, samples=samples,
                     samples_per_s=samples / elapsed if elapsed else nan, update_s=elapsed,
                     skipped=skipped)
        return stats

    def get_weights(self) -> dict[str, np.ndarray]:
        """Same format as :meth:`Policy.get_weights`."""
        return _weights_of(self.model)

    def set_weights(self, weights: Mapping[str, np.ndarray]) -> None:
        """Replace the network's weights; Adam's moments stay as they are (use :meth:`load_state_dict` to
        move weights and optimiser state together, :meth:`reset_optimizer` to clear them)."""
        _load_weights(self.model, weights)

    def state_dict(self) -> dict[str, Any]:
        """A snapshot of network and optimiser state together: copies, so training on does not change it
        (torch's own state dicts alias the live tensors). Tensors and plain Python values only, so it
        saves and loads under ``torch.load(weights_only=True)``."""
        return copy.deepcopy({"model": self.model.state_dict(), "optimizer": self.optimizer.state_dict(),
                              "updates": self.updates, "hyperparameters": dict(self.hyperparameters)})

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Load a :meth:`state_dict` of a learner with the same model config. The state is copied, so
        one snapshot can seed several learners (the best member's state after selection)."""
        state = copy.deepcopy(dict(state))
        try:
            self.model.load_state_dict(state["model"])
            self.optimizer.load_state_dict(state["optimizer"])
        except (KeyError, RuntimeError, ValueError) as error:
            raise LearnerError(f"learner state: cannot load ({error})") from None
        self.updates = int(state.get("updates", 0))
        if "hyperparameters" in state:  # (checkpoints before evolution.explore hold none: the config's)
            self.set_hyperparameters({k: float(v) for k, v in state["hyperparameters"].items()})
        # Loaded moments come back contiguous; give them the parameter's layout (channels_last convs).
        for parameter in self.model.parameters():
            moments = self.optimizer.state.get(parameter, {})
            for key, value in moments.items():
                if isinstance(value, torch.Tensor) and value.shape == parameter.shape:
                    moments[key] = torch.empty_like(parameter).copy_(value)

    def reset_optimizer(self) -> None:
        """Fresh Adam state (moments and step counts), same learning rate."""
        self.optimizer = self._new_optimizer()
