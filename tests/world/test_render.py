"""The renderer: colours at cell centres, the vectorised drawing against a slow per-entity oracle, GIF and
SVG files, and the errors a caller can cause."""

from __future__ import annotations

import subprocess
import sys
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from PIL import Image

from mapper_pbt.world import render
from mapper_pbt.world.maps import from_ascii, load_map
from mapper_pbt.world.render import FrameState, render_frame, save_gif
from mapper_pbt.world.render_svg import save_svg

SVG = "{http://www.w3.org/2000/svg}"

# A: agent, B: a done agent (standing on its goal), X: A's goal, C: cooperative dynamic obstacle,
# N: non-cooperative dynamic obstacle, '#': static obstacle.
TINY = """
#....N
.A..X.
..C..B
"""


def tiny_state(**changes) -> FrameState:
    grid = from_ascii(TINY)
    a, b, g = grid.markers["A"][0], grid.markers["B"][0], grid.markers["X"][0]
    fields = dict(obstacles=grid.obstacles, agent_pos=[a, b], agent_goal=[g, b], agent_done=[False, True],
                  dynamic_pos=[grid.markers["C"][0], grid.markers["N"][0]], dynamic_cooperative=[True, False])
    fields.update(changes)
    return FrameState(**fields)


def centre(image: np.ndarray, cell: tuple[int, int], cell_px: int) -> tuple[int, ...]:
    return tuple(int(v) for v in image[cell[0] * cell_px + cell_px // 2, cell[1] * cell_px + cell_px // 2])


@pytest.mark.parametrize("cell_px", [1, 3, 8, 9])
def test_colour_at_each_cell_centre(cell_px: int) -> None:
    image = render_frame(tiny_state(), cell_px=cell_px)
    assert image.shape == (3 * cell_px, 6 * cell_px, 3) and image.dtype == np.uint8
    assert centre(image, (0, 0), cell_px) == render.OBSTACLE_RGB
    assert centre(image, (1, 1), cell_px) == render.AGENT_RGB
    assert centre(image, (2, 5), cell_px) == render.AGENT_DONE_RGB
    assert centre(image, (1, 4), cell_px) == render.GOAL_RGB
    assert centre(image, (2, 2), cell_px) == render.DYNAMIC_COOPERATIVE_RGB
    assert centre(image, (0, 5), cell_px) == render.DYNAMIC_NON_COOPERATIVE_RGB
    assert centre(image, (0, 2), cell_px) == render.FREE_RGB


def test_shapes_leave_the_cell_corners_to_the_background() -> None:
    image = render_frame(tiny_state(), cell_px=8)
    for cell in [(1, 1), (2, 5), (2, 2), (0, 5)]:  # circles and triangles do not fill their cell
        assert tuple(image[cell[0] * 8, cell[1] * 8]) in {render.FREE_RGB, render.GOAL_RGB}
    assert tuple(image[1 * 8, 4 * 8]) == render.GOAL_RGB  # a goal fills its cell


def test_the_colours_are_distinguishable() -> None:
    colours = [render.FREE_RGB, render.OBSTACLE_RGB, render.GOAL_RGB, render.AGENT_RGB, render.AGENT_DONE_RGB,
               render.DYNAMIC_COOPERATIVE_RGB, render.DYNAMIC_NON_COOPERATIVE_RGB]
    assert len(set(colours)) == len(colours)
    blue_a, blue_b = np.array(render.DYNAMIC_COOPERATIVE_RGB), np.array(render.DYNAMIC_NON_COOPERATIVE_RGB)
    assert np.abs(blue_a - blue_b).sum() > 150 and blue_a[2] > blue_a[0] and blue_b[2] > blue_b[0]


def test_an_agent_that_left_the_map_is_not_drawn() -> None:
    image = render_frame(tiny_state(agent_visible=[True, False], agent_pos=[(1, 1), (-1, -1)]), cell_px=8)
    assert centre(image, (2, 5), 8) == render.GOAL_RGB  # only its goal remains
    assert centre(image, (1, 1), 8) == render.AGENT_RGB


def test_paths_and_waypoints_in_the_agents_hue_only_while_not_done() -> None:
    paths = [np.array([(1, 2), (1, 3)]), np.array([(0, 1), (0, 2)])]
    state = tiny_state(paths=paths, waypoints=[(1, 3), (0, 2)])
    image = render_frame(state, cell_px=8)
    path_hue = tuple(int(v) for v in render.agent_hues(2, render.PATH_SATURATION, render.PATH_VALUE)[0])
    waypoint_hue = tuple(int(v) for v in render.agent_hues(2, render.WAYPOINT_SATURATION,
                                                           render.WAYPOINT_VALUE)[0])
    assert centre(image, (1, 2), 8) == path_hue
    assert centre(image, (1, 3), 8) == waypoint_hue
    assert centre(image, (0, 1), 8) == render.FREE_RGB  # agent 1 is done: no guidance drawn
    assert centre(image, (0, 2), 8) == render.FREE_RGB
    assert tuple(image[1 * 8, 2 * 8]) == render.FREE_RGB  # a path dot is small
    no_waypoint = render_frame(tiny_state(paths=paths, waypoints=[(-1, -1), (0, 2)]), cell_px=8)
    assert centre(no_waypoint, (1, 3), 8) == path_hue


def test_agent_hues_differ_between_neighbours() -> None:
    hues = render.agent_hues(150, 1.0, 1.0).astype(int)
    assert hues.shape == (150, 3)
    assert (np.abs(np.diff(hues, axis=0)).sum(axis=1) > 60).all()


def reference_render(state: FrameState, cell_px: int) -> np.ndarray:
    """The slow obvious renderer: one cell and one entity at a time, in the documented drawing order."""
    shapes = render.sprites(cell_px)
    image = np.zeros((state.height * cell_px, state.width * cell_px, 3), dtype=np.uint8)
    for row in range(state.height):
        for col in range(state.width):
            colour = render.OBSTACLE_RGB if state.obstacles[row, col] else render.FREE_RGB
            image[row * cell_px : (row + 1) * cell_px, col * cell_px : (col + 1) * cell_px] = colour

    def draw(cell, sprite, colour) -> None:
        for dr, dc in zip(sprite.rows, sprite.cols, strict=True):
            image[cell[0] * cell_px + dr, cell[1] * cell_px + dc] = colour

    path_hues = render.agent_hues(state.num_agents, render.PATH_SATURATION, render.PATH_VALUE)
    waypoint_hues = render.agent_hues(state.num_agents, render.WAYPOINT_SATURATION, render.WAYPOINT_VALUE)
    for agent in range(state.num_agents):
        if state.paths is not None and state.agent_visible[agent] and not state.agent_done[agent]:
            for cell in state.paths[agent]:
                draw(cell, shapes["dot"], path_hues[agent])
    for agent in range(state.num_agents):
        draw(state.agent_goal[agent], shapes["cell"], render.GOAL_RGB)
    for agent in range(state.num_agents):
        if (state.waypoints is not None and state.agent_visible[agent] and not state.agent_done[agent]
                and (state.waypoints[agent] >= 0).all()):
            draw(state.waypoints[agent], shapes["plus"], waypoint_hues[agent])
    for index in range(state.num_dynamic):
        colour = (render.DYNAMIC_COOPERATIVE_RGB if state.dynamic_cooperative[index]
                  else render.DYNAMIC_NON_COOPERATIVE_RGB)
        draw(state.dynamic_pos[index], shapes["triangle"], colour)
    for agent in range(state.num_agents):
        if state.agent_visible[agent]:
            colour = render.AGENT_DONE_RGB if state.agent_done[agent] else render.AGENT_RGB
            draw(state.agent_pos[agent], shapes["circle"], colour)
    return image


def random_state(rng: np.random.Generator, height: int, width: int, agents: int, dynamic: int,
                 guidance: bool = True) -> FrameState:
    obstacles = rng.random((height, width)) < 0.2
    free = np.argwhere(~obstacles)
    cells = free[rng.choice(len(free), size=2 * agents + dynamic, replace=False)]
    paths = [free[rng.choice(len(free), size=int(rng.integers(0, 12)))] for _ in range(agents)]
    waypoints = np.where(rng.random((agents, 1)) < 0.8, cells[:agents] + 0, -1)
    return FrameState(obstacles, cells[:agents], cells[agents : 2 * agents], rng.random(agents) < 0.3,
                      cells[2 * agents :], rng.random(dynamic) < 0.5, paths=paths if guidance else None,
                      waypoints=waypoints if guidance else None, agent_visible=rng.random(agents) < 0.9,
                      step=int(rng.integers(100)))


@pytest.mark.parametrize("seed", range(4))
def test_vectorised_drawing_equals_the_slow_oracle(seed: int) -> None:
    rng = np.random.default_rng(seed)
    state = random_state(rng, int(rng.integers(3, 25)), int(rng.integers(3, 25)), 6, 5)
    for cell_px in (1, 5, 8):
        np.testing.assert_array_equal(render_frame(state, cell_px), reference_render(state, cell_px))


def test_sprites_cover_the_cell_centre_and_stay_inside() -> None:
    for cell_px in range(1, 17):
        for name, sprite in render.sprites(cell_px).items():
            cells = set(zip(sprite.rows.tolist(), sprite.cols.tolist(), strict=True))
            assert (cell_px // 2, cell_px // 2) in cells, (name, cell_px)
            assert all(0 <= r < cell_px and 0 <= c < cell_px for r, c in cells), (name, cell_px)


def test_a_large_map_renders_every_entity_kind() -> None:
    """150 agents and 140 dynamic obstacles on the 120x130 map, with paths and waypoints: every entity is
    drawn at its own cell (the speed of this case is a benchmark, not a test: about 6 ms on one core)."""
    grid = load_map("120_130")
    rng = np.random.default_rng(0)
    free = np.argwhere(~grid.obstacles)
    cells = free[rng.choice(len(free), size=150 + 150 + 140, replace=False)]
    paths = [free[rng.choice(len(free), size=80)] for _ in range(150)]
    state = FrameState(grid.obstacles, cells[:150], cells[150:300], rng.random(150) < 0.3, cells[300:],
                       rng.random(140) < 0.5, paths=paths, waypoints=cells[150:300])
    frame = render_frame(state)
    assert frame.shape == (120 * 8, 130 * 8, 3)
    centre = lambda cell: tuple(int(v) for v in frame[cell[0] * 8 + 4, cell[1] * 8 + 4])  # noqa: E731
    done = state.agent_done
    for i in range(150):
        assert centre(cells[i]) == (render.AGENT_DONE_RGB if done[i] else render.AGENT_RGB)
    for k in range(140):
        blue = render.DYNAMIC_COOPERATIVE_RGB if state.dynamic_cooperative[k] else render.DYNAMIC_NON_COOPERATIVE_RGB
        assert centre(cells[300 + k]) == blue
    obstacle = tuple(np.argwhere(grid.obstacles)[0])
    assert centre(obstacle) == render.OBSTACLE_RGB


def moving_states(frames: int = 3) -> list[FrameState]:
    return [tiny_state(agent_pos=[(1, 1 + t), (2, 5)], dynamic_pos=[(2, 2 - t % 2), (0, 5)], step=t)
            for t in range(frames)]


def test_gif_round_trips_with_pillow(tmp_path) -> None:
    states = moving_states(3)
    path = save_gif(states, tmp_path / "deep" / "er" / "episode.gif", fps=5, cell_px=4)
    assert path.exists() and sorted(p.name for p in path.parent.iterdir()) == ["episode.gif"]
    with Image.open(path) as gif:
        assert gif.n_frames == 3
        assert gif.size == (6 * 4, 3 * 4)
        assert gif.info["loop"] == 0
        assert gif.info["duration"] == 200
        first = np.asarray(gif.convert("RGB"))
    np.testing.assert_array_equal(first, render_frame(states[0], 4))  # the palette is exact


def test_gif_accepts_rendered_images_and_mixes(tmp_path) -> None:
    states = moving_states(2)
    frames = [render_frame(states[0], 8), states[1]]
    with Image.open(save_gif(frames, tmp_path / "mixed.gif")) as gif:
        assert gif.n_frames == 2 and gif.size == (48, 24)


def test_svg_parses_and_animates_every_agent_and_obstacle(tmp_path) -> None:
    states = moving_states(4)
    path = save_svg(states, tmp_path / "svg" / "episode.svg", fps=2, cell_px=10)
    root = ET.parse(path).getroot()
    assert root.tag == f"{SVG}svg" and root.get("width") == "60" and root.get("height") == "30"
    shapes = list(root.iter())
    agents = [e for e in shapes if e.get("class") == "agent"]
    dynamic = [e for e in shapes if e.get("class") == "dynamic"]
    assert len(agents) == 2 and len(dynamic) == 2
    for element in agents + dynamic:
        animations = element.findall(f"{SVG}animate")
        assert animations, element.get("id")
        for animation in animations:
            assert len(animation.get("values").split(";")) == len(animation.get("keyTimes").split(";"))
            assert animation.get("calcMode") == "discrete" and animation.get("dur") == "2s"
            assert animation.get("repeatCount") == "indefinite"
    moving = {a.get("attributeName"): a for a in agents[0].findall(f"{SVG}animate")}
    assert moving["cx"].get("values") == "15;25;35;45" and moving["cx"].get("keyTimes") == "0;0.25;0.5;0.75"
    obstacles = root.find(f"{SVG}g[@id='obstacles']")
    assert sum(int(r.get("width")) for r in obstacles) == 10 * int(states[0].obstacles.sum())


def test_svg_of_a_large_episode_is_valid_xml(tmp_path) -> None:
    rng = np.random.default_rng(3)
    base = random_state(rng, 30, 40, 12, 9)
    states = [FrameState(base.obstacles, base.agent_pos, base.agent_goal, base.agent_done, base.dynamic_pos,
                         base.dynamic_cooperative, paths=base.paths if t % 2 else None,
                         waypoints=base.waypoints, step=t, agent_visible=base.agent_visible)
              for t in range(5)]
    root = ET.parse(save_svg(states, tmp_path / "large.svg")).getroot()
    assert len([e for e in root.iter() if e.get("class") == "agent"]) == 12
    assert len([e for e in root.iter() if e.get("class") == "dynamic"]) == 9


@pytest.mark.parametrize(
    ("changes", "words"),
    [
        (dict(agent_goal=[(1, 4)]), ["agent_goal", "(1, 2)", "(2, 2)"]),
        (dict(agent_done=[True, False, True]), ["agent_done", "(3,)", "(2,)"]),
        (dict(dynamic_cooperative=[True]), ["dynamic_cooperative", "(1,)", "(2,)"]),
        (dict(agent_visible=[[True, True]]), ["agent_visible", "(1, 2)", "(2,)"]),
        (dict(agent_pos=[(1, 1, 0), (2, 5, 0)]), ["agent_pos", "(2, 3)"]),
        (dict(waypoints=[(1, 1)]), ["waypoints", "(1, 2)", "(2, 2)"]),
        (dict(paths=[np.array([(1, 2)])]), ["paths", "2", "1"]),
        (dict(paths=[np.array([1, 2, 3]), np.zeros((0, 2), int)]), ["paths[0]", "(3,)"]),
        (dict(obstacles=np.zeros(6, bool)), ["obstacles", "(6,)"]),
        (dict(agent_pos=[(1.5, 1.0), (2.0, 5.0)]), ["agent_pos", "float"]),
        (dict(dynamic_pos=[(2, 2), (0, 6)]), ["dynamic_pos", "(0, 6)", "3x6"]),
        (dict(agent_goal=[(-1, 4), (2, 5)]), ["agent_goal", "(-1, 4)"]),
    ],
)
def test_bad_arrays_name_the_field_and_the_shapes(changes: dict, words: list[str]) -> None:
    with pytest.raises(ValueError) as error:
        tiny_state(**changes)
    for word in words:
        assert word in str(error.value), (word, str(error.value))


def test_no_dynamic_obstacles_and_empty_paths_are_fine() -> None:
    state = tiny_state(dynamic_pos=np.zeros((0, 2)), dynamic_cooperative=[], paths=[[], np.zeros((0, 2))])
    assert state.num_dynamic == 0
    assert centre(render_frame(state, 4), (2, 2), 4) == render.FREE_RGB


def test_frame_state_copies_and_freezes_its_arrays() -> None:
    positions = np.array([(1, 1), (2, 5)])
    state = tiny_state(agent_pos=positions)
    positions[0] = (0, 3)
    assert tuple(state.agent_pos[0]) == (1, 1)
    with pytest.raises(ValueError):
        state.agent_pos[0, 0] = 2


def test_bad_calls_of_the_writers(tmp_path) -> None:
    with pytest.raises(ValueError, match="cell_px"):
        render_frame(tiny_state(), cell_px=0)
    with pytest.raises(ValueError, match="empty"):
        save_gif([], tmp_path / "x.gif")
    with pytest.raises(ValueError, match="same size"):
        save_gif([render_frame(tiny_state(), 4), render_frame(tiny_state(), 8)], tmp_path / "x.gif")
    with pytest.raises(ValueError, match="fps"):
        save_gif([tiny_state()], tmp_path / "x.gif", fps=0)
    other = FrameState(tiny_state().obstacles, [(0, 1)], [(0, 2)], [False], np.zeros((0, 2), int), [])
    with pytest.raises(ValueError, match="agent_pos"):
        save_svg([tiny_state(), other], tmp_path / "x.svg")
    assert list(tmp_path.iterdir()) == []  # nothing half-written is left behind


def test_a_failed_write_leaves_neither_the_file_nor_a_temp_file(tmp_path, monkeypatch) -> None:
    def broken_save(self, *args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(Image.Image, "save", broken_save)
    with pytest.raises(OSError, match="disk full"):
        save_gif(moving_states(2), tmp_path / "episode.gif")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.subprocess
def test_render_imports_neither_torch_nor_ray_nor_matplotlib() -> None:
    code = ("import sys, mapper_pbt.world.render; "
            "print(sorted(m for m in ('torch', 'ray', 'matplotlib') if m in sys.modules))")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert result.stdout.strip() == "[]"
