"""The world's sections: :class:`WorldConfig` (map, agents, dynamic obstacles, goals, time limit),
:class:`ObservationConfig`, :class:`GuidanceConfig`, :class:`RewardConfig` (and its presets) and
:class:`EnvConfig`, which holds them. Part of :mod:`mapper_pbt.config`."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import Field, model_validator

from ..errors import MapError
from ..map_specs import parse_spec, varies_with_seed
from .base import _Section


class WorldConfig(_Section):
    """The grid world: map, population of the world, rules of motion and episode length."""

    map: str = Field("20_20", description="Bundled map name (20_20, 32_32, 60_65_easy, 60_65_hard, 120_130, "
                     "costco, ...), a path to a MovingAI .map file, 'random', or a generated map "
                     "'generate:KIND?NAME=VALUE&...' (mapper_pbt.map_specs; KIND warehouse, random, rooms, maze).")
    random_height: int = Field(32, ge=2, le=1024, description="Rows of a map='random' map.")
    random_width: int = Field(32, ge=2, le=1024, description="Columns of a map='random' map (may differ).")
    random_density: float = Field(0.15, ge=0.0, lt=1.0, description="Obstacle share of a random map.")
    random_map_seed: int | None = Field(None, description="Seed of the random map; None derives it from each "
                                        "world's seed, so every world gets its own map.")
    map_pool: tuple[str, ...] | None = Field(None, description="Maps to draw from instead of `map` (each "
                                             "entry as `map` accepts: a bundled name, a .map file, 'random', a "
                                             "generate: spec; a spec without seed= is a family, one layout per "
                                             "seed); when set, `map` is not used. An entry is drawn uniformly "
                                             "(repeat one to weight it) per world or per episode (map_draw). "
                                             "Maps of different sizes may be mixed: the world is as large as "
                                             "the largest map the pool can give, the cells beyond a smaller map "
                                             "are obstacles (mapper_pbt.world.map_source).")
    map_draw: Literal["per_world", "per_episode"] = Field("per_world", description="'per_world' (default, as "
                                                          "before): each world keeps one map for the run (a "
                                                          "pool entry drawn from its seed; 'random' and "
                                                          "generate: specs without seed= are drawn from its "
                                                          "seed). 'per_episode': every episode draws its map "
                                                          "anew, entry and map seed from (world seed, episode "
                                                          "index) (seeds.episode_map; bit 45, never an "
                                                          "evaluation suite's seed); each episode row's `map` "
                                                          "names the map it was played on. Needs map_pool or "
                                                          "a map that varies with its seed.")
    num_agents: int = Field(4, ge=1, le=4096, description="Learning agents per world (paper stage 1: 4).")
    num_dynamic: int = Field(10, ge=0, le=4096, description="Dynamic obstacles per world (paper stage 1: 10).")
    non_cooperative_share: float = Field(0.5, ge=0.0, le=1.0, description="Share of dynamic obstacles that "
                                         "ignore agents (paper: 0.5; the authors' code: 0.6).")
    goal_range: int | None = Field(7, ge=1, description="Starts lie within +/- goal_range cells (a square "
                                   "window) of their goal; None = anywhere (paper stage 1: 7, stage 2: None).")
    corner_cutting: bool = Field(False, description="Allow a diagonal step past a static obstacle on one side. "
                                 "Default False (the MovingAI octile rule; a robot cannot pass through a shelf "
                                 "corner); the authors' code allows it.")
    done_agents: Literal["stay", "disappear"] = Field("stay", description="An agent on its goal stays there, "
                                                     "visible and blocking (paper, code), or leaves the map.")
    time_limit: int | None = Field(None, ge=1, description="Episode length in steps; None = time_limit_factor "
                                   "x the longest initial A* path (the code's rule).")
    time_limit_factor: float = Field(4.0, gt=0.0, le=1000.0, description="Multiplier of the longest initial A* "
                                     "path length (at most 1000, so the step limit fits an integer).")
    done_fraction: float = Field(1.0, gt=0.0, le=1.0, description="The episode ends once at least this share of "
                                 "agents is done (paper: all; the code: more than 0.99).")
    heuristic: Literal["octile", "euclidean"] = Field("octile", description="A* heuristic; both are admissible "
                                                       "for 8-connected moves of cost 1 and sqrt(2).")
    dynamic_goal_pool: int = Field(1024, ge=1, description="Dynamic obstacles draw goals from at most this many "
                                   "free cells per map (all of them on maps up to this size), so each goal's "
                                   "cost-to-go field is computed once and shared; it costs 4 bytes x cells per "
                                   "goal drawn.")
    dynamic_view_radius: int = Field(7, ge=1, le=64, description="How far a dynamic obstacle sees the entities "
                                     "it replans around.")
    dynamic_patience: int | None = Field(10, ge=1, le=2**31 - 1, description="Steps without moving after which "
                                         "a dynamic obstacle gives up its goal and draws the next one; None = "
                                         "never (the authors' obstacles). Default 10: without it obstacles jam "
                                         "for good in the hard maps' passages (docs/experiments/recipe/README.md).")

    @model_validator(mode="before")
    @classmethod
    def _map_is_a_name(cls, data: Any) -> Any:
        if isinstance(data, dict) and isinstance(data.get("map"), int | float) and not isinstance(data["map"], bool):
            raise ValueError(f"map = {data['map']!r}: expected a map name; YAML reads 20_20 as the number 2020, "
                             "so quote map names: map: '20_20'")
        pool = data.get("map_pool") if isinstance(data, dict) else None
        if pool is not None:
            if isinstance(pool, str) or not isinstance(pool, list | tuple):
                raise ValueError(f"map_pool = {pool!r}: expected a list of map names or specs, or null")
            for index, entry in enumerate(pool):
                if not isinstance(entry, str) or not entry:
                    hint = ("; YAML reads 20_20 as the number 2020, so quote map names"
                            if isinstance(entry, int | float) and not isinstance(entry, bool) else "")
                    raise ValueError(f"map_pool[{index}] = {entry!r}: expected a map name, a .map file, 'random' "
                                     f"or a generate: spec{hint}")
        return data

    @model_validator(mode="after")
    def _check(self) -> WorldConfig:
        if self.map == "random" and self.random_height * self.random_width < 2:
            raise ValueError("random map needs at least 2 cells")
        for where, spec in [("map", self.map)] + [(f"map_pool[{i}]", e) for i, e in enumerate(self.map_pool or ())]:
            if spec.startswith("generate:"):  # a generated map's spec: checked now, not when a world starts
                try:
                    parse_spec(spec)
                except MapError as error:
                    raise ValueError(str(error) if where == "map" else f"{where}: {error}") from None
        if self.map_pool is not None and not self.map_pool:
            raise ValueError("map_pool = []: expected at least one map, or null (then `map` is used)")
        if self.map_draw == "per_episode":
            if self.random_map_seed is not None:
                raise ValueError(f"random_map_seed = {self.random_map_seed}: it fixes the map seed, but map_draw "
                                 "= 'per_episode' draws one per episode; expected random_map_seed null")
            if self.map_pool is None and not varies_with_seed(self.map):
                raise ValueError(f"map_draw = 'per_episode': map = {self.map!r} is one fixed map; expected a "
                                 "map_pool, 'random' or a generate: spec without seed=")
        return self


class ObservationConfig(_Section):
    """The 3 x (2r+1) x (2r+1) egocentric image and the waypoint vector (code notes, 'Observation')."""

    view_radius: int = Field(7, ge=1, le=32, description="Sensing range r; the image is (2r+1)^2 "
                             "(paper: 7, i.e. 15 x 15).")
    trajectory: bool = Field(True, description="Channel 1 shows trajectories; False is the 'w/o traj' ablation "
                             "(channel 1 constant 1).")
    agent_trail: tuple[float, ...] = Field((-0.3, -0.2, -0.1), description="Added at other agents' positions "
                                           "of t-1, t-2, ... (older is fainter; its length is the history).")
    dynamic_trail: tuple[float, ...] = Field((-0.8, -0.7, -0.6), description="Added at dynamic obstacles' "
                                             "positions of t-1, t-2, ...; same length as agent_trail.")
    trail_order: Literal["recent_strongest", "paper"] = Field("recent_strongest", description="Which end of "
                                                             "the trail gets the strongest value. "
                                                             "'recent_strongest' (the authors' code): t-1 gets the "
                                                             "first value of each trail. 'paper' (its text: an "
                                                             "earlier point 'has a smaller value than the later "
                                                             "one'): the order is reversed, t-1 gets the last.")

    @model_validator(mode="after")
    def _check(self) -> ObservationConfig:
        if len(self.agent_trail) != len(self.dynamic_trail) or not 1 <= len(self.agent_trail) <= 8:
            raise ValueError(f"agent_trail and dynamic_trail must have the same length 1..8, got "
                             f"{len(self.agent_trail)} and {len(self.dynamic_trail)}")
        return self

    @property
    def image_shape(self) -> tuple[int, int, int]:
        side = 2 * self.view_radius + 1
        return (3, side, side)


class GuidanceConfig(_Section):
    """The global planner's reference path and the waypoints the policy heads for (paper IV-D)."""

    enabled: bool = Field(True, description="False is the 'w/o guid' ablation: the vector points to the final "
                          "goal, channel 2 is constant, no off-route term.")
    mode: Literal["waypoints", "carrot"] = Field("waypoints", description="'waypoints': A* on the static map "
                                                  "at reset, waypoints every waypoint_interval cells (paper). "
                                                  "'carrot': A* every step on the static map plus seen "
                                                  "entities, waypoint carrot_lookahead cells ahead (the code).")
    waypoint_interval: int = Field(5, ge=1, description="Cells between waypoints along the path. 5 keeps the "
                                   "next waypoint inside a 7-cell view even after a short detour.")
    waypoint_reach: float = Field(1.5, ge=0.0, description="Switch to the next waypoint once within this "
                                  "Euclidean distance of the current one (1.5 = on it or adjacent).")
    replan_interval: int = Field(0, ge=0, description="Re-plan the reference path from the agent's cell every "
                                 "N steps (0 = never; the paper notes it may be updated rarely).")
    carrot_lookahead: int = Field(3, ge=1, description="'carrot' mode: the waypoint is this many path cells ahead.")


#: Table II of the paper: the reward's one statement. RewardConfig's field defaults are these values and the
#: 'paper' preset is this dict, so neither restates the other.
PAPER_REWARD: dict[str, float | bool] = dict(
    move=-0.1, wait=-0.5, collision_static=-5.0, collision_agent=-5.0, collision_dynamic=-5.0, oscillation=-0.3,
    oscillation_on_wait=False, off_route_weight=0.3, goal=30.0)

REWARD_PRESETS: dict[str, dict[str, float | bool]] = {
    "paper": PAPER_REWARD,
    # The authors' code (code notes, 'Reward').
    "code": dict(move=-0.01, wait=-0.02, collision_static=-5.0, collision_agent=-0.25, collision_dynamic=-0.25,
                 oscillation=-0.3, oscillation_on_wait=True, off_route_weight=0.5, goal=30.0),
}


class RewardConfig(_Section):
    """Per-agent per-step reward (Table II). ``preset`` fills every field; fields given explicitly win."""

    preset: Literal["paper", "code"] = Field("paper", description="Named value set: 'paper' (Table II) or "
                                             "'code' (the authors' code).")
    # Defaults: Table II (PAPER_REWARD), stated once above.
    move: float = Field(PAPER_REWARD["move"], description="Step penalty for a move (or attempted move).")
    wait: float = Field(PAPER_REWARD["wait"], description="Step penalty for waiting (higher than moving, to "
                        "encourage exploring).")
    collision_static: float = Field(PAPER_REWARD["collision_static"], description="Blocked by a static obstacle "
                                    "or the map edge.")
    collision_agent: float = Field(PAPER_REWARD["collision_agent"], description="Blocked by another agent "
                                   "(occupied, swap, contest, crossing).")
    collision_dynamic: float = Field(PAPER_REWARD["collision_dynamic"], description="Blocked by a dynamic "
                                     "obstacle.")
    oscillation: float = Field(PAPER_REWARD["oscillation"], description="Returning to the cell of two steps ago.")
    oscillation_on_wait: bool = Field(PAPER_REWARD["oscillation_on_wait"], description="Also fire the oscillation "
                                      "penalty when standing still (the code does).")
    off_route_weight: float = Field(PAPER_REWARD["off_route_weight"], ge=0.0, description="lambda: weight of the "
                                    "Euclidean distance to the nearest reference-path cell.")
    goal: float = Field(PAPER_REWARD["goal"], description="Reward for reaching the goal, given once.")

    @model_validator(mode="before")
    @classmethod
    def _expand_preset(cls, data: Any) -> Any:
        if isinstance(data, dict):
            preset = data.get("preset", "paper")
            if preset in REWARD_PRESETS:
                return {**REWARD_PRESETS[preset], **data}
        return data


class EnvConfig(_Section):
    """Everything one world needs: its rules, the observation, guidance and reward."""

    world: WorldConfig = WorldConfig()
    observation: ObservationConfig = ObservationConfig()
    guidance: GuidanceConfig = GuidanceConfig()
    reward: RewardConfig = RewardConfig()
