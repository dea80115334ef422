"""Headless rendering of the grid world from plain arrays: RGB frames and animated GIFs (animated SVGs, in the
same look: :mod:`mapper_pbt.world.render_svg`).

The look is the paper's (Fig. 2): white free cells, gray static obstacles, black goal cells, orange circles
for agents and blue triangles for dynamic obstacles. On top of that: a paler orange for agents that are done,
two blues (light = cooperative, dark = non-cooperative), each agent's reference path as small dots and its
current waypoint as a plus mark, both in a hue of the agent's own.

Call sequence::

    state = FrameState(obstacles, agent_pos, agent_goal, agent_done, dynamic_pos, dynamic_cooperative,
                       paths=paths, waypoints=waypoints, step=t)
    image = render_frame(state, cell_px=8)          # uint8[H*8, W*8, 3]
    save_gif([state0, state1, ...], "episode.gif")  # or already rendered images
    render_svg.save_svg([state0, state1, ...], "episode.svg")  # one file, positions animated with SMIL

Drawing is vectorised: every sprite is a precomputed list of pixel offsets inside a cell, and all
entities of one kind are stamped with a single fancy-indexed assignment. This module imports numpy and
pillow only (no torch, ray or matplotlib), so any process can render.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import NamedTuple

import numpy as np
from PIL import Image

from ..results.files import atomic_write_path

#: Colours, RGB. The paper's figure: white free cells, gray obstacles, black goals, orange agents, blue
#: dynamic obstacles. The done tint is paler so a finished agent still reads as an agent on its black goal.
FREE_RGB = (255, 255, 255)
OBSTACLE_RGB = (128, 128, 128)
GOAL_RGB = (0, 0, 0)
AGENT_RGB = (255, 140, 0)
AGENT_DONE_RGB = (255, 206, 150)
DYNAMIC_COOPERATIVE_RGB = (90, 160, 255)
DYNAMIC_NON_COOPERATIVE_RGB = (20, 40, 150)

#: Saturation and value of an agent's hue for its path dots (light, so they stay behind everything) and
#: its waypoint mark (strong, so the current target stands out).
PATH_SATURATION, PATH_VALUE = 0.45, 1.0
WAYPOINT_SATURATION, WAYPOINT_VALUE = 1.0, 0.8

_GOLDEN = 0.6180339887498949  # hue step between agents: consecutive agents get far-apart hues


@dataclass(frozen=True, eq=False)
class FrameState:
    """Everything one frame shows, as plain arrays; positions are (row, col) cells.

    ``obstacles`` is ``bool[H, W]``; ``agent_pos`` and ``agent_goal`` are ``int[N, 2]``; ``agent_done`` is
    ``bool[N]``; ``dynamic_pos`` is ``int[D, 2]`` and ``dynamic_cooperative`` ``bool[D]``. Optional:
    ``paths`` (one ``int[L, 2]`` reference path per agent), ``waypoints`` (``int[N, 2]``; a row with a
    negative coordinate means "no waypoint"), ``step`` (the time step, metadata) and ``agent_visible``
    (``bool[N]``, default all True; False = a done agent that left the map, drawn nowhere).

    The arrays are copied, made read-only and checked at construction: a shape that does not fit, or a
    position off the map, is a ValueError naming the field and the shapes.
    """

    obstacles: np.ndarray
    agent_pos: np.ndarray
    agent_goal: np.ndarray
    agent_done: np.ndarray
    dynamic_pos: np.ndarray
    dynamic_cooperative: np.ndarray
    paths: list[np.ndarray] | None = None
    waypoints: np.ndarray | None = None
    step: int | None = None
    agent_visible: np.ndarray | None = None

    def __post_init__(self) -> None:
        obstacles = _frozen(np.array(self.obstacles, dtype=bool))
        if obstacles.ndim != 2 or obstacles.shape[0] < 1 or obstacles.shape[1] < 1:
            raise ValueError(f"FrameState.obstacles: expected a 2-D bool[H, W] grid, got shape "
                             f"{obstacles.shape}")
        height, width = obstacles.shape
        agent_pos = _cells("agent_pos", self.agent_pos)
        num_agents = agent_pos.shape[0]
        agent_goal = _cells("agent_goal", self.agent_goal, num_agents, "agent_pos")
        agent_done = _flags("agent_done", self.agent_done, num_agents, "agent_pos")
        dynamic_pos = _cells("dynamic_pos", self.dynamic_pos)
        dynamic_cooperative = _flags("dynamic_cooperative", self.dynamic_cooperative, dynamic_pos.shape[0],
                                     "dynamic_pos")
        if self.agent_visible is None:
            agent_visible = _frozen(np.ones(num_agents, dtype=bool))
        else:
            agent_visible = _flags("agent_visible", self.agent_visible, num_agents, "agent_pos")
        waypoints = None
        if self.waypoints is not None:
            waypoints = _cells("waypoints", self.waypoints, num_agents, "agent_pos")
        paths = None
        if self.paths is not None:
            if len(self.paths) != num_agents:
                raise ValueError(f"FrameState.paths: expected one path per agent ({num_agents}, like "
                                 f"agent_pos {agent_pos.shape}), got {len(self.paths)}")
            paths = [_cells(f"paths[{index}]", path) for index, path in enumerate(self.paths)]
        _check_on_map("agent_pos", agent_pos[agent_visible], height, width)
        _check_on_map("agent_goal", agent_goal, height, width)
        _check_on_map("dynamic_pos", dynamic_pos, height, width)
        if waypoints is not None:
            _check_on_map("waypoints", waypoints[(waypoints >= 0).all(axis=1)], height, width)
        for index, path in enumerate(paths or ()):
            _check_on_map(f"paths[{index}]", path, height, width)
        for name, value in (("obstacles", obstacles), ("agent_pos", agent_pos), ("agent_goal", agent_goal),
                            ("agent_done", agent_done), ("dynamic_pos", dynamic_pos),
                            ("dynamic_cooperative", dynamic_cooperative), ("agent_visible", agent_visible),
                            ("waypoints", waypoints), ("paths", paths)):
            object.__setattr__(self, name, value)

    @property
    def height(self) -> int:
        return self.obstacles.shape[0]

    @property
    def width(self) -> int:
        return self.obstacles.shape[1]

    @property
    def num_agents(self) -> int:
        return self.agent_pos.shape[0]

    @property
    def num_dynamic(self) -> int:
        return self.dynamic_pos.shape[0]


def _frozen(array: np.ndarray) -> np.ndarray:
    array.setflags(write=False)
    return array


def _cells(name: str, value: object, expected: int | None = None, like: str = "") -> np.ndarray:
    """``value`` as a read-only int64[K, 2] copy; ValueError naming ``name`` if it is not one."""
    array = np.array(value)
    if array.size == 0:
        array = array.reshape(0, 2) if array.ndim < 2 or array.shape[-1] != 2 else array
        array = array.astype(np.int64)
    if array.ndim != 2 or array.shape[1] != 2:
        raise ValueError(f"FrameState.{name}: expected shape (K, 2) of (row, col) cells, got {array.shape}")
    if not np.issubdtype(array.dtype, np.integer):
        raise ValueError(f"FrameState.{name}: expected integer cells, got dtype {array.dtype}")
    if expected is not None and array.shape[0] != expected:
        raise ValueError(f"FrameState.{name}: shape {array.shape} does not match {like} {(expected, 2)}; "
                         f"expected ({expected}, 2)")
    return _frozen(array.astype(np.int64))


def _flags(name: str, value: object, expected: int, like: str) -> np.ndarray:
    """``value`` as a read-only bool[expected] copy; ValueError naming ``name`` if the shape differs."""
    array = np.array(value, dtype=bool)
    if array.shape != (expected,):
        raise ValueError(f"FrameState.{name}: shape {array.shape} does not match {like} ({expected}, 2); "
                         f"expected ({expected},)")
    return _frozen(array)


def _check_on_map(name: str, cells: np.ndarray, height: int, width: int) -> None:
    outside = (cells[:, 0] < 0) | (cells[:, 0] >= height) | (cells[:, 1] < 0) | (cells[:, 1] >= width)
    if outside.any():
        row, col = cells[np.argmax(outside)]
        raise ValueError(f"FrameState.{name}: cell ({row}, {col}) lies off the {height}x{width} map "
                         f"(obstacles shape {(height, width)}); expected 0 <= row < {height}, "
                         f"0 <= col < {width}")


class Sprite(NamedTuple):
    """Pixel offsets (d_row, d_col) inside a cell that a shape covers."""

    rows: np.ndarray
    cols: np.ndarray


def _sprite(mask: np.ndarray) -> Sprite:
    rows, cols = np.nonzero(mask)
    return Sprite(_frozen(rows.astype(np.int64)), _frozen(cols.astype(np.int64)))


@lru_cache(maxsize=16)
def sprites(cell_px: int) -> dict[str, Sprite]:
    """The sprites of one cell size: 'cell' (full square), 'circle', 'triangle', 'dot' and 'plus'.

    Pixel (i, j) of a cell has its centre at (i + 0.5, j + 0.5); a shape covers a pixel whose centre lies
    inside it. Every shape covers the cell's central pixel (cell_px // 2, cell_px // 2), whatever the size.
    """
    centre = np.arange(cell_px) + 0.5
    y, x = np.meshgrid(centre, centre, indexing="ij")
    half = cell_px / 2
    circle = (y - half) ** 2 + (x - half) ** 2 <= max(0.4 * cell_px, 0.5) ** 2  # 80% of the cell wide
    top, bottom = 0.1 * cell_px, 0.9 * cell_px  # apex up, base down, 80% of the cell tall and wide
    triangle = (y >= top) & (y <= bottom) & (np.abs(x - half) <= (y - top) / (bottom - top) * 0.4 * cell_px)
    side = max(1, cell_px // 4)  # a dot a quarter of the cell wide: visible, yet leaves the cell white
    start = cell_px // 2 - side // 2
    dot = np.zeros((cell_px, cell_px), dtype=bool)
    dot[start : start + side, start : start + side] = True
    arm, thick = max(1, round(0.3 * cell_px)), max(1, cell_px // 8)
    lo, hi = cell_px // 2 - arm, cell_px // 2 + arm
    band = slice(cell_px // 2 - thick // 2, cell_px // 2 - thick // 2 + thick)
    plus = np.zeros((cell_px, cell_px), dtype=bool)
    plus[max(lo, 0) : hi + 1, band] = True
    plus[band, max(lo, 0) : hi + 1] = True
    masks = dict(cell=np.ones((cell_px, cell_px), dtype=bool), circle=circle, triangle=triangle, dot=dot,
                 plus=plus)
    return {name: _sprite(mask) for name, mask in masks.items()}


@lru_cache(maxsize=64)
def agent_hues(num_agents: int, saturation: float, value: float) -> np.ndarray:
    """uint8[N, 3] (read-only): agent i's colour, hue i * golden ratio (mod 1), at the given saturation and
    value, so that the same agent has the same hue in every frame."""
    hue = (np.arange(num_agents) * _GOLDEN) % 1.0
    sector = np.floor(hue * 6.0).astype(np.int64) % 6
    fraction = hue * 6.0 - np.floor(hue * 6.0)
    p = np.full_like(hue, value * (1.0 - saturation))
    q = value * (1.0 - saturation * fraction)
    t = value * (1.0 - saturation * (1.0 - fraction))
    v = np.full_like(hue, value)
    table = np.stack([np.stack([v, t, p], -1), np.stack([q, v, p], -1), np.stack([p, v, t], -1),
                      np.stack([p, q, v], -1), np.stack([t, p, v], -1), np.stack([v, p, q], -1)])
    rgb = table[sector, np.arange(num_agents)]
    return _frozen(np.round(rgb * 255).astype(np.uint8))


def _stamp(image: np.ndarray, cells: np.ndarray, sprite: Sprite, colours: np.ndarray, cell_px: int) -> None:
    """Draw ``sprite`` at every cell of ``cells`` (int[M, 2]) in ``colours`` (uint8[3] or uint8[M, 3]).

    One fancy-indexed assignment for all M entities: pixel rows are cell_row * cell_px + sprite row offset.
    Where entities overlap, the later one in ``cells`` wins.
    """
    if cells.shape[0] == 0:
        return
    rows = cells[:, 0, None] * cell_px + sprite.rows[None, :]
    cols = cells[:, 1, None] * cell_px + sprite.cols[None, :]
    colours = np.asarray(colours, dtype=np.uint8)
    image[rows, cols] = colours[:, None, :] if colours.ndim == 2 else colours


def _check_cell_px(cell_px: int) -> int:
    if isinstance(cell_px, bool) or not isinstance(cell_px, int | np.integer) or cell_px < 1:
        raise ValueError(f"cell_px = {cell_px!r}: expected an integer >= 1 (pixels per cell side)")
    return int(cell_px)


def render_frame(state: FrameState, cell_px: int = 8) -> np.ndarray:
    """The frame as ``uint8[H * cell_px, W * cell_px, 3]`` RGB.

    Drawn bottom to top: cells (free white, obstacle gray), reference-path dots of agents not yet done,
    goal cells (black), waypoint marks, dynamic obstacles (triangles, light blue = cooperative, dark blue =
    non-cooperative), visible agents (orange circles; paler once done).
    """
    cell_px = _check_cell_px(cell_px)
    shapes = sprites(cell_px)
    height, width = state.obstacles.shape
    cell_rgb = np.where(state.obstacles[..., None], np.uint8(OBSTACLE_RGB), np.uint8(FREE_RGB))
    cell_rgb = cell_rgb.astype(np.uint8)
    image = np.empty((height, cell_px, width, cell_px, 3), dtype=np.uint8)
    image[...] = cell_rgb[:, None, :, None, :]
    image = image.reshape(height * cell_px, width * cell_px, 3)

    guided = state.agent_visible & ~state.agent_done  # done agents need no guidance any more
    if state.paths is not None:
        lengths = np.array([len(path) for path in state.paths], dtype=np.int64) * guided
        if lengths.sum():
            cells = np.concatenate([path for path, keep in zip(state.paths, guided, strict=True) if keep])
            owner = np.repeat(np.arange(state.num_agents), lengths)
            colours = agent_hues(state.num_agents, PATH_SATURATION, PATH_VALUE)[owner]
            _stamp(image, cells, shapes["dot"], colours, cell_px)
    _stamp(image, state.agent_goal, shapes["cell"], np.uint8(GOAL_RGB), cell_px)
    if state.waypoints is not None:
        keep = guided & (state.waypoints >= 0).all(axis=1)
        colours = agent_hues(state.num_agents, WAYPOINT_SATURATION, WAYPOINT_VALUE)[keep]
        _stamp(image, state.waypoints[keep], shapes["plus"], colours, cell_px)
    dynamic_rgb = np.where(state.dynamic_cooperative[:, None], np.uint8(DYNAMIC_COOPERATIVE_RGB),
                           np.uint8(DYNAMIC_NON_COOPERATIVE_RGB)).astype(np.uint8)
    _stamp(image, state.dynamic_pos, shapes["triangle"], dynamic_rgb, cell_px)
    visible = state.agent_visible
    agent_rgb = np.where(state.agent_done[visible, None], np.uint8(AGENT_DONE_RGB), np.uint8(AGENT_RGB))
    _stamp(image, state.agent_pos[visible], shapes["circle"], agent_rgb.astype(np.uint8), cell_px)
    return image


def auto_cell_px(height: int, width: int, target_px: int = 720, smallest: int = 4, largest: int = 24) -> int:
    """Pixels per cell so that the longer side of an ``height`` x ``width`` map is about ``target_px``: a
    20x20 map gets 24-pixel cells (not a 160-pixel thumbnail), 120x130 gets 5."""
    return int(min(largest, max(smallest, target_px // max(height, width, 1))))


#: The legend under a captioned frame: (label, sprite, colour) drawn at LEGEND_CELL_PX.
LEGEND_CELL_PX = 12
_LEGEND = (("agent", "circle", AGENT_RGB), ("on its goal", "circle", AGENT_DONE_RGB), ("goal", "cell", GOAL_RGB),
           ("static obstacle", "cell", OBSTACLE_RGB), ("dynamic obstacle", "triangle", DYNAMIC_COOPERATIVE_RGB),
           ("blind dynamic obstacle", "triangle", DYNAMIC_NON_COOPERATIVE_RGB), ("path", "dot", None),
           ("waypoint", "plus", None))


@lru_cache(maxsize=8)
def _font():
    from PIL import ImageFont

    return ImageFont.load_default()


def _text(draw, xy: tuple[int, int], text: str) -> None:
    """Draw black ``text`` at ``xy`` without anti-aliasing (the GIF's palette stays exact)."""
    draw.text(xy, text, fill=(0, 0, 0), font=_font())


@lru_cache(maxsize=64)
def _text_width(text: str) -> int:
    """Pixels ``text`` covers as :func:`_text` draws it (without anti-aliasing glyphs come out wider than
    Pillow's measure of them)."""
    from PIL import ImageDraw

    picture = Image.new("L", (12 * len(text) + 16, 20), 255)
    draw = ImageDraw.Draw(picture)
    draw.fontmode = "1"
    draw.text((0, 0), text, fill=0, font=_font())
    inked = np.flatnonzero((np.asarray(picture) < 128).any(axis=0))
    return int(inked.max()) + 1 if len(inked) else 0


@lru_cache(maxsize=8)
def legend_band(width_px: int) -> np.ndarray:
    """uint8[h, width_px, 3]: the legend's entries, wrapped onto as many lines as ``width_px`` needs."""
    from PIL import ImageDraw

    cell, gap, line = LEGEND_CELL_PX, 6, LEGEND_CELL_PX + 4
    hue = agent_hues(1, WAYPOINT_SATURATION, WAYPOINT_VALUE)[0]
    path_hue = agent_hues(1, PATH_SATURATION, PATH_VALUE)[0]
    widths = [cell + 3 + _text_width(label) for label, _, _ in _LEGEND]
    places, x, y = [], 4, 0
    for w in widths:
        if x > 4 and x + w > width_px - 4:
            x, y = 4, y + line
        places.append((x, y))
        x += w + gap
    image = np.full((y + line, width_px, 3), FREE_RGB, dtype=np.uint8)
    shapes = sprites(cell)
    for (_label, shape, colour), (x, y) in zip(_LEGEND, places, strict=True):
        if colour is None:
            colour = path_hue if shape == "dot" else hue
        sprite = shapes[shape]
        rows, cols = y + 2 + sprite.rows, x + sprite.cols
        keep = cols < width_px
        image[rows[keep], cols[keep]] = np.asarray(colour, dtype=np.uint8)
    picture = Image.fromarray(image)
    draw = ImageDraw.Draw(picture)
    draw.fontmode = "1"
    for (label, _, _), (x, y) in zip(_LEGEND, places, strict=True):
        _text(draw, (x + cell + 3, y + 2), label)
    return np.asarray(picture)


def captioned(image: np.ndarray, text: str) -> np.ndarray:
    """``image`` with a line of ``text`` (the step counter) and the legend under it."""
    from PIL import ImageDraw

    width = image.shape[1]
    band = Image.new("RGB", (width, 16), FREE_RGB)
    draw = ImageDraw.Draw(band)
    draw.fontmode = "1"
    _text(draw, (4, 2), text)
    return np.concatenate([image, np.asarray(band), legend_band(width)], axis=0)


def step_caption(state: FrameState, last_step: int | None) -> str:
    """'step t / T, arrived k / N' for the frame of ``state``."""
    step = "?" if state.step is None else str(state.step)
    total = f" / {last_step}" if last_step is not None else ""
    return f"step {step}{total}, arrived {int(state.agent_done.sum())} / {state.num_agents}"


def _check_fps(fps: float) -> float:
    if not fps > 0:
        raise ValueError(f"fps = {fps!r}: expected a positive number of frames per second")
    return float(fps)


def _gif_palette(num_agents: int, images: Sequence[np.ndarray]) -> Image.Image:
    """One palette for every frame: the colours render_frame draws for up to ``num_agents`` agents, plus
    those of the frames given as ``images``. Exact when they are at most 256; otherwise reduced to 256 by
    an octree (the path and waypoint hues of many agents then share entries). A fixed palette quantises a
    large frame in about a millisecond, where Pillow's default adaptive palette per frame takes tens."""
    fixed = np.array([FREE_RGB, OBSTACLE_RGB, GOAL_RGB, AGENT_RGB, AGENT_DONE_RGB, DYNAMIC_COOPERATIVE_RGB,
                      DYNAMIC_NON_COOPERATIVE_RGB], dtype=np.uint8)
    parts = [fixed, agent_hues(num_agents, PATH_SATURATION, PATH_VALUE),
             agent_hues(num_agents, WAYPOINT_SATURATION, WAYPOINT_VALUE)]
    parts += [np.unique(image.reshape(-1, 3), axis=0) for image in images]
    colours = np.unique(np.concatenate(parts), axis=0)
    if len(colours) > 256:
        return Image.fromarray(colours[None]).quantize(256, method=Image.Quantize.FASTOCTREE)
    palette = Image.new("P", (1, 1))
    flat = colours.reshape(-1).tolist()
    palette.putpalette(flat + flat[:3] * (256 - len(colours)))
    return palette


def save_gif(frames: Sequence[FrameState | np.ndarray], path: str | Path, fps: float = 8,
             cell_px: int | None = 8, caption: bool = False) -> Path:
    """Write an animated GIF that loops forever; ``frames`` are FrameStates or rendered uint8[h, w, 3].

    All frames must have the same size. FrameStates are rendered one at a time and kept only as 8-bit
    palette images. Pillow merges consecutive identical frames into one longer frame, so a GIF of a scene
    that stands still has fewer frames than ``frames``. ``cell_px`` None: :func:`auto_cell_px` of the first
    FrameState's map. ``caption``: under every FrameState a step counter ('step t / T, arrived k / N') and
    the legend (``mapper-pbt render`` writes its GIFs so).
    """
    fps = _check_fps(fps)
    if cell_px is None:
        first = next((f for f in frames if isinstance(f, FrameState)), None)
        cell_px = 8 if first is None else auto_cell_px(first.height, first.width)
    cell_px = _check_cell_px(cell_px)
    if len(frames) == 0:
        raise ValueError("save_gif: frames is empty; expected at least one FrameState or image")
    sizes, images, num_agents = [], [], 0
    for index, frame in enumerate(frames):
        if isinstance(frame, FrameState):
            sizes.append((frame.height * cell_px, frame.width * cell_px, 3))
            num_agents = max(num_agents, frame.num_agents)
            continue
        image = np.asarray(frame)
        if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
            raise ValueError(f"save_gif: frames[{index}] has shape {image.shape} and dtype {image.dtype}; "
                             "expected uint8[h, w, 3] or a FrameState")
        sizes.append(image.shape)
        images.append(image)
    for index, size in enumerate(sizes):
        if size != sizes[0]:
            raise ValueError(f"save_gif: frames[{index}] is {size[0]}x{size[1]} pixels, frames[0] is "
                             f"{sizes[0][0]}x{sizes[0][1]} (cell_px = {cell_px}); expected all frames the "
                             "same size")
    palette = _gif_palette(num_agents, images)

    last_step = max((f.step for f in frames if isinstance(f, FrameState) and f.step is not None), default=None)

    def pictures() -> Iterator[Image.Image]:
        for frame in frames:
            if isinstance(frame, FrameState):
                image = render_frame(frame, cell_px)
                if caption:
                    image = captioned(image, step_caption(frame, last_step))
            else:
                image = np.asarray(frame)
            yield Image.fromarray(image).quantize(palette=palette, dither=Image.Dither.NONE)

    def write(temp: str) -> None:
        stream = pictures()
        first = next(stream)
        first.save(temp, format="GIF", save_all=True, append_images=stream, duration=round(1000.0 / fps),
                   loop=0)

    return atomic_write_path(path, write)

