"""What a batched world gives back: the metrics of a finished episode (:class:`EpisodeMetrics`, with the
:data:`COLLISION_KINDS`), the arrays of one step (:class:`StepResult`) and the read-only view of one world a
controller gets (:class:`WorldView`). Plain dataclasses over numpy; :mod:`mapper_pbt.world.batched` makes them
and re-exports them."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

COLLISION_KINDS = ("static", "agent", "dynamic")


@dataclass(frozen=True)
class EpisodeMetrics:
    """What the world measures about one finished episode (code notes, 'Metrics')."""

    world: int
    seed: int
    episode: int
    steps: int
    num_agents: int
    success_rate: float  # fraction of agents on their goal at the end
    all_success: bool  # every agent reached its goal (CSR)
    collision_rate: float  # fraction of agents with at least one collision of any kind
    collisions_static: int
    collisions_agent: int
    collisions_dynamic: int
    makespan: int  # step at which the last agent arrived; the episode length if some never did
    sum_of_costs: int  # sum over agents of arrival step (episode length for those that never arrived)
    extra_time_ratio: float  # mean over arrived agents of (arrival - A* length) / A* length; NaN if none
    mean_return: float  # shaped return, mean over agents
    returns: np.ndarray = field(repr=False)  # per-agent shaped return
    # per-agent sum_t gamma^t r_t (the world's discount: a rollout worker's is a2c.gamma; else 1, the return)
    discounted_returns: np.ndarray | None = field(default=None, repr=False)
    reached: int = 0  # agents that reached their goal (the sparse signal)
    dynamic_replans: int = 0
    dynamic_goal_draws: int = 0
    done: np.ndarray | None = field(default=None, repr=False)  # per-agent: on its goal at the end
    dynamic_stuck: int = 0  # dynamic obstacles that had not moved for STUCK_STEPS steps at the end


@dataclass
class StepResult:
    """Views of the world's preallocated arrays, valid until the next step. Flat [B*N] unless noted."""

    reward: np.ndarray  # shaped reward (float32)
    reached: np.ndarray  # sparse signal: arrived at the goal in this step
    done: np.ndarray  # no return flows past this step: arrived, or its episode ended
    acted: np.ndarray  # was not done before this step (only these learn from it)
    collision: np.ndarray  # 0 none, 1 static, 2 agent, 3 dynamic (int8)
    moved: np.ndarray
    episode_over: np.ndarray  # [B]


#: A dynamic obstacle that has not moved for this many steps counts as stuck (EpisodeMetrics.dynamic_stuck).
STUCK_STEPS = 50


@dataclass(frozen=True)
class WorldView:
    """What a controller may read of one world, as read-only arrays (``BatchedWorld.view``)."""

    world_id: int  # id() of the BatchedWorld: a controller keeps per-world memory keyed by it
    seed: int
    episode: int  # the world's episode index
    step: int  # the time step of the episode (0 right after a reset)
    corner_cutting: bool
    obstacles: np.ndarray  # bool[H, W]
    cost: np.ndarray  # float64[H, W]: cost of entering each cell (1 free, inf obstacle)
    occupancy: np.ndarray  # int32[H, W]: 0 empty, i + 1 agent i, -(k + 1) dynamic obstacle k
    agent_pos: np.ndarray  # int64[N, 2] (row, col)
    agent_goal: np.ndarray  # int64[N, 2]
    agent_done: np.ndarray  # bool[N]

    @property
    def num_agents(self) -> int:
        return int(self.agent_pos.shape[0])

    @property
    def height(self) -> int:
        return int(self.cost.shape[0])

    @property
    def width(self) -> int:
        return int(self.cost.shape[1])
