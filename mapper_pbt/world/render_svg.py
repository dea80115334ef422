"""Animated SVG replays of the grid world (:func:`save_svg`, :func:`svg_document`): one file, the static map
drawn once and every entity's position animated with discrete SMIL, in the look of
:mod:`mapper_pbt.world.render` (whose colours, sprites and hues it uses). numpy only, like ``render``."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from xml.sax.saxutils import escape

import numpy as np

from ..results.files import atomic_write_path
from .render import (
    AGENT_DONE_RGB,
    AGENT_RGB,
    DYNAMIC_COOPERATIVE_RGB,
    DYNAMIC_NON_COOPERATIVE_RGB,
    FREE_RGB,
    GOAL_RGB,
    OBSTACLE_RGB,
    PATH_SATURATION,
    PATH_VALUE,
    WAYPOINT_SATURATION,
    WAYPOINT_VALUE,
    FrameState,
    _check_cell_px,
    _check_fps,
    agent_hues,
    auto_cell_px,
)


def _hex(rgb: Sequence[int]) -> str:
    return "#{:02x}{:02x}{:02x}".format(*(int(c) for c in rgb))


class _Timeline:
    """Discrete SMIL timing of one animation: ``frames`` frames of 1 / fps seconds each, looping forever."""

    def __init__(self, frames: int, fps: float) -> None:
        self.frames = frames
        self.timing = f'dur="{frames / fps:.6g}s" calcMode="discrete" repeatCount="indefinite"'

    def animate(self, name: str, values: Sequence[str], always: bool = False) -> tuple[str, str]:
        """(static attribute, <animate> element or "") for ``values[frame]``.

        Only the frames where the value changes are listed (keyTimes change / frames), so an entity that
        stands still costs nothing per frame. ``always`` gives an <animate> even to a constant value.
        """
        static = f' {name}="{values[0]}"'
        changes = [0] + [i for i in range(1, len(values)) if values[i] != values[i - 1]]
        if len(changes) == 1 and not always:
            return static, ""
        key_times = ";".join(f"{i / self.frames:.6g}" for i in changes)
        listed = ";".join(values[i] for i in changes)
        return static, (f'<animate attributeName="{name}" values="{listed}" keyTimes="{key_times}" '
                        f'{self.timing}/>')

    def shape(self, tag: str, fixed: str, attributes: dict[str, Sequence[str]], always: str = "") -> str:
        """One element whose attributes step through ``attributes[name][frame]``; ``always`` names the
        attribute that is animated even when constant, so that every entity is an animated element."""
        head, body = "", ""
        for name, values in attributes.items():
            static, animate = self.animate(name, values, always=name == always)
            head += static
            body += animate
        return f"<{tag} {fixed}{head}>{body}</{tag}>"


def _shown(flags: np.ndarray) -> list[str]:
    return ["visible" if flag else "hidden" for flag in flags]


def svg_document(states: Sequence[FrameState], fps: float = 8, cell_px: int | None = 8) -> str:
    """The animated SVG of ``states`` as text (see :func:`save_svg`; ``cell_px`` None: :func:`auto_cell_px`)."""
    if cell_px is None and len(states) and isinstance(states[0], FrameState):
        cell_px = auto_cell_px(states[0].height, states[0].width)
    fps, cell_px = _check_fps(fps), _check_cell_px(8 if cell_px is None else cell_px)
    if len(states) == 0:
        raise ValueError("save_svg: states is empty; expected at least one FrameState")
    first = states[0]
    for index, state in enumerate(states):
        if not isinstance(state, FrameState):
            raise ValueError(f"save_svg: states[{index}] is a {type(state).__name__}; expected a FrameState")
        if not np.array_equal(state.obstacles, first.obstacles):
            raise ValueError(f"save_svg: states[{index}].obstacles (shape {state.obstacles.shape}) differs "
                             f"from states[0].obstacles (shape {first.obstacles.shape}); the static map is "
                             "drawn once")
        if (state.num_agents, state.num_dynamic) != (first.num_agents, first.num_dynamic):
            raise ValueError(f"save_svg: states[{index}] has agent_pos {state.agent_pos.shape} and "
                             f"dynamic_pos {state.dynamic_pos.shape}, states[0] has {first.agent_pos.shape} "
                             f"and {first.dynamic_pos.shape}; expected the same entities in every frame")
    timeline = _Timeline(len(states), fps)
    height, width = first.obstacles.shape
    num_agents, num_dynamic = first.num_agents, first.num_dynamic
    half = cell_px / 2

    def coordinates(positions: list[np.ndarray], axis: int, offset: float) -> list[list[str]]:
        """[entity][frame] pixel coordinate strings of cell positions [frame][entity, (row, col)]."""
        stacked = np.stack(positions)[:, :, axis] * cell_px + offset
        return [[f"{v:g}" for v in column] for column in stacked.T]

    steps = [state.step for state in states if state.step is not None]
    description = f"{len(states)} frames at {fps:g} fps"
    if steps:
        description += f", steps {steps[0]}..{steps[-1]}"
    out = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{width * cell_px}" height="{height * cell_px}" '
           f'viewBox="0 0 {width * cell_px} {height * cell_px}" shape-rendering="crispEdges">',
           f"<desc>{escape(description)}</desc>",
           f'<rect id="free" x="0" y="0" width="{width * cell_px}" height="{height * cell_px}" '
           f'fill="{_hex(FREE_RGB)}"/>',
           f'<g id="obstacles" fill="{_hex(OBSTACLE_RGB)}">']
    for row in range(height):  # one rect per horizontal run of obstacle cells
        line = np.concatenate([[0], first.obstacles[row].astype(np.int8), [0]])
        edges = np.flatnonzero(np.diff(line))
        for start, stop in zip(edges[::2], edges[1::2], strict=True):
            out.append(f'<rect x="{start * cell_px}" y="{row * cell_px}" width="{(stop - start) * cell_px}" '
                       f'height="{cell_px}"/>')
    out.append("</g>")

    visible = np.stack([state.agent_visible for state in states])  # [frame, agent]
    done = np.stack([state.agent_done for state in states])
    guided = visible & ~done

    if any(state.paths is not None for state in states):
        path_rgb = agent_hues(num_agents, PATH_SATURATION, PATH_VALUE)
        out.append(f'<g id="paths" fill="none" stroke-width="{max(1.0, cell_px / 8):g}" '
                   'stroke-linecap="round" stroke-linejoin="round">')
        for agent in range(num_agents):
            # One polyline per distinct path of this agent, shown on the frames where it is the current one.
            current: list[bytes | None] = []
            distinct: dict[bytes, np.ndarray] = {}
            for frame, state in enumerate(states):
                path = state.paths[agent] if state.paths is not None and guided[frame, agent] else None
                key = path.tobytes() if path is not None and len(path) else None
                if key is not None:
                    distinct.setdefault(key, path)
                current.append(key)
            for version, (key, path) in enumerate(distinct.items()):
                points = " ".join(f"{c * cell_px + half:g},{r * cell_px + half:g}" for r, c in path)
                out.append(timeline.shape(
                    "polyline", f'class="path" id="path-{agent}-{version}" stroke="{_hex(path_rgb[agent])}" '
                    f'points="{points}"', {"visibility": _shown([k == key for k in current])}))
        out.append("</g>")

    goals = [state.agent_goal for state in states]
    goal_x, goal_y = coordinates(goals, 1, 0.0), coordinates(goals, 0, 0.0)
    out.append(f'<g id="goals" fill="{_hex(GOAL_RGB)}">')
    for agent in range(num_agents):
        out.append(timeline.shape("rect", f'class="goal" id="goal-{agent}" width="{cell_px}" '
                                  f'height="{cell_px}"', {"x": goal_x[agent], "y": goal_y[agent]}))
    out.append("</g>")

    if any(state.waypoints is not None for state in states):
        waypoint_rgb = agent_hues(num_agents, WAYPOINT_SATURATION, WAYPOINT_VALUE)
        marks = [state.waypoints if state.waypoints is not None else np.full((num_agents, 2), -1)
                 for state in states]
        shown = guided & np.stack([(m >= 0).all(axis=1) for m in marks])
        marks = [np.where(on[:, None], m, 0) for m, on in zip(marks, shown, strict=True)]
        mark_x, mark_y = coordinates(marks, 1, half), coordinates(marks, 0, half)
        arm = max(1.0, 0.3 * cell_px)
        out.append(f'<defs><path id="plus" d="M{-arm:g},0 H{arm:g} M0,{-arm:g} V{arm:g}"/></defs>')
        out.append(f'<g id="waypoints" fill="none" stroke-width="{max(1, cell_px // 8)}">')
        for agent in range(num_agents):
            out.append(timeline.shape(
                "use", f'class="waypoint" id="waypoint-{agent}" href="#plus" '
                f'stroke="{_hex(waypoint_rgb[agent])}"',
                {"x": mark_x[agent], "y": mark_y[agent], "visibility": _shown(shown[:, agent])}))
        out.append("</g>")

    extent = 0.4 * cell_px  # the raster sprites' size: 80% of the cell
    corners = f"0,{-extent:g} {extent:g},{extent:g} {-extent:g},{extent:g}"
    out.append(f'<defs><polygon id="triangle" points="{corners}"/></defs>')
    dynamic = [state.dynamic_pos for state in states]
    dynamic_x, dynamic_y = coordinates(dynamic, 1, half), coordinates(dynamic, 0, half)
    cooperative = np.stack([state.dynamic_cooperative for state in states]).reshape(len(states), num_dynamic)
    colours = {True: _hex(DYNAMIC_COOPERATIVE_RGB), False: _hex(DYNAMIC_NON_COOPERATIVE_RGB)}
    out.append('<g id="dynamic">')
    for index in range(num_dynamic):
        out.append(timeline.shape("use", f'class="dynamic" id="dynamic-{index}" href="#triangle"',
                                  {"x": dynamic_x[index], "y": dynamic_y[index],
                                   "fill": [colours[bool(c)] for c in cooperative[:, index]]}, always="x"))
    out.append("</g>")

    agents = [np.where(state.agent_visible[:, None], state.agent_pos, 0) for state in states]
    agent_x, agent_y = coordinates(agents, 1, half), coordinates(agents, 0, half)
    tints = {True: _hex(AGENT_DONE_RGB), False: _hex(AGENT_RGB)}
    out.append('<g id="agents">')
    for agent in range(num_agents):
        out.append(timeline.shape("circle", f'class="agent" id="agent-{agent}" r="{extent:g}"',
                                  {"cx": agent_x[agent], "cy": agent_y[agent],
                                   "fill": [tints[bool(d)] for d in done[:, agent]],
                                   "visibility": _shown(visible[:, agent])}, always="cx"))
    out.append("</g>")
    out.append("</svg>")
    return "\n".join(out) + "\n"


def save_svg(states: Sequence[FrameState], path: str | Path, fps: float = 8, cell_px: int | None = 8) -> Path:
    """Write one animated SVG of ``states`` that loops forever.

    The static map (free background, obstacles merged into one rect per horizontal run) is drawn once; every
    agent, dynamic obstacle, goal, path and waypoint is one shape whose attributes step through the frames
    with SMIL ``<animate calcMode="discrete">`` over keyTimes i / frames, each frame lasting 1 / fps
    seconds. Every agent and dynamic obstacle carries at least one <animate>, even when it never moves.
    All states must share the static map and the numbers of agents and dynamic obstacles.
    """
    text = svg_document(states, fps, cell_px)
    return atomic_write_path(path, lambda temp: Path(temp).write_text(text, encoding="utf-8"))
