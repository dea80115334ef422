"""The replay page: one self-contained HTML file that plays a recorded episode (:class:`Trajectory`).

    page = replay_page(trajectory, title="lra_star on 20_20, seed 3", facts={"success": "1.00"})
    save_replay(trajectory, "episode.html", title=..., facts=...)     # atomic write

The page (``replay.html`` beside this module: markup, style and script, no network) draws on a canvas: the
map, agents with their ids and goals, trails, dynamic obstacles (blind ones marked), collisions by kind
where and when they happen, and for a selected agent its reference path, waypoint and whole trail. Play,
pause, speed, a step slider, single steps, a per-agent table (arrived at step, waiting steps, collisions)
that selects the agent, and the share of agents arrived over time. ``window.replay`` exposes the page's
state (``step``, ``positionsAt(t)``, ``selected``, ``selectedPath()``, ``benchmark(ms)``, ...) for tests and
``mapper-pbt bench render``.

The trajectory travels compactly: every position is one cell index ``row * W + col`` (uint16 when the map has
fewer than 65535 cells, else uint32; the largest value means "off the map"), each array deflated (zlib) and
base64-encoded in a JSON block the page inflates with the browser's ``DecompressionStream``. A 120x130 episode
with 150 agents, 40 dynamic obstacles and 512 steps is well under 1 MB. This module imports numpy only.
"""

from __future__ import annotations

import base64
import html
import json
import zlib
from collections.abc import Mapping
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from ..results.files import atomic_write_path
from .render import (
    AGENT_DONE_RGB,
    AGENT_RGB,
    DYNAMIC_COOPERATIVE_RGB,
    DYNAMIC_NON_COOPERATIVE_RGB,
    GOAL_RGB,
    OBSTACLE_RGB,
    agent_hues,
)
from .trajectory import Trajectory

#: Version of the JSON block the page reads (bump when its fields change).
FORMAT = 1
#: Collision colours by kind (static, agent, dynamic): red, magenta, violet.
COLLISION_RGB = ((220, 30, 30), (200, 0, 200), (110, 60, 220))


def _packed(array: np.ndarray) -> str:
    """Little-endian bytes of ``array``, deflated (zlib format) and base64-encoded."""
    data = np.ascontiguousarray(array)
    data = data.astype(data.dtype.newbyteorder("<"), copy=False)
    return base64.b64encode(zlib.compress(data.tobytes(), 9)).decode("ascii")


def _cells(positions: np.ndarray, width: int, dtype: type, none: int) -> np.ndarray:
    """(row, col) -> row * width + col; a negative row -> ``none``."""
    positions = np.asarray(positions, dtype=np.int64)
    index = positions[..., 0] * width + positions[..., 1]
    return np.where(positions[..., 0] < 0, none, index).astype(dtype)


def _rgb(colour: Any) -> str:
    return "#{:02x}{:02x}{:02x}".format(*(int(c) for c in colour))


def page_data(trajectory: Trajectory, title: str = "", facts: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The JSON block of the page (module doc)."""
    height, width = trajectory.shape
    wide = height * width >= np.iinfo(np.uint16).max
    dtype, none = (np.uint32, int(np.iinfo(np.uint32).max)) if wide else (np.uint16, int(np.iinfo(np.uint16).max))
    paths = trajectory.paths
    path_cells = (np.concatenate([_cells(v.cells, width, dtype, none) for v in paths]) if paths
                  else np.zeros(0, dtype=dtype))
    counts = trajectory.collision_counts()
    return {
        "format": FORMAT, "title": title, "facts": {str(k): str(v) for k, v in (facts or {}).items()},
        "height": height, "width": width, "steps": trajectory.steps, "numAgents": trajectory.num_agents,
        "numDynamic": trajectory.num_dynamic, "cellType": "u32" if wide else "u16", "none": none,
        "obstacles": _packed(trajectory.obstacles.astype(np.uint8)),
        "agents": _packed(_cells(trajectory.agent_pos, width, dtype, none)),
        "dynamic": _packed(_cells(trajectory.dynamic_pos, width, dtype, none)),
        "waypoints": _packed(_cells(trajectory.waypoints, width, dtype, none)),
        "goals": _cells(trajectory.agent_goal, width, np.int64, none).tolist(),
        "cooperative": [bool(c) for c in trajectory.dynamic_cooperative],
        "arrival": [int(a) for a in trajectory.arrival],
        "waiting": [int(w) for w in trajectory.waiting_steps()],
        "collisionCounts": counts.tolist(),
        "success": [round(float(s), 6) for s in trajectory.success_over_time()],
        # (step, agent, kind, target cell) per collision; the target may lie off the map (-1: none)
        "collisions": _packed(_collision_rows(trajectory)),
        "numCollisions": int(len(trajectory.collisions)),
        "pathAgent": [v.agent for v in paths], "pathFrom": [v.first_frame for v in paths],
        "pathLength": [len(v.cells) for v in paths], "pathCells": _packed(path_cells),
        "colours": {"agent": _rgb(AGENT_RGB), "agentDone": _rgb(AGENT_DONE_RGB), "goal": _rgb(GOAL_RGB),
                    "obstacle": _rgb(OBSTACLE_RGB), "cooperative": _rgb(DYNAMIC_COOPERATIVE_RGB),
                    "blind": _rgb(DYNAMIC_NON_COOPERATIVE_RGB),
                    "collision": [_rgb(c) for c in COLLISION_RGB],
                    "hues": [_rgb(c) for c in agent_hues(trajectory.num_agents, 1.0, 0.8)]},
    }


def _collision_rows(trajectory: Trajectory) -> np.ndarray:
    height, width = trajectory.shape
    target = trajectory.collision_cells()
    inside = (target[:, 0] >= 0) & (target[:, 0] < height) & (target[:, 1] >= 0) & (target[:, 1] < width)
    index = np.where(inside, target[:, 0] * width + target[:, 1], -1)
    rows = np.stack([trajectory.collisions[:, 0], trajectory.collisions[:, 1], trajectory.collisions[:, 2], index],
                    axis=1) if len(trajectory.collisions) else np.zeros((0, 4), dtype=np.int64)
    return rows.astype(np.int32)


def replay_page(trajectory: Trajectory, title: str = "", facts: Mapping[str, Any] | None = None) -> str:
    """The page's HTML text (module doc); ``facts`` are shown under the title (method, seed, success...)."""
    template = resources.files(__package__).joinpath("replay.html").read_text(encoding="utf-8")
    data = json.dumps(page_data(trajectory, title, facts), separators=(",", ":"))
    # Inside <script type="application/json">, only "</" could end the block early.
    data = data.replace("</", "<\\/")
    return template.replace("__TITLE__", html.escape(title or "episode replay")).replace("__DATA__", data)


def save_replay(trajectory: Trajectory, path: str | Path, title: str = "",
                facts: Mapping[str, Any] | None = None) -> Path:
    """Write the replay page of ``trajectory`` to ``path`` (atomically)."""
    text = replay_page(trajectory, title, facts)
    return atomic_write_path(path, lambda temp: Path(temp).write_text(text, encoding="utf-8"))
