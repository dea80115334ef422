"""The replay page as a user sees it: a real headless Chromium (Debian's chromium and chromium-driver, which
.ci/run installs) driven with selenium, on pages of episodes recorded by the world itself.

Never skipped: a missing browser is a failure (mapper_pbt.browser raises BrowserError naming the package).
"""

from __future__ import annotations

import io
import json

import numpy as np
import pytest
from PIL import Image
from selenium.webdriver.common.by import By

from mapper_pbt.browser import chromium, console_errors, open_page
from mapper_pbt.config import env_config_from_kwargs
from mapper_pbt.evaluation.episode import load_controller, play
from mapper_pbt.world import render
from mapper_pbt.world.replay import page_data, save_replay

pytestmark = pytest.mark.subprocess  # a browser and its driver are processes of their own


@pytest.fixture(scope="module")
def episodes(tmp_path_factory):
    """Two recorded episodes on the 20x20 map, as pages: random actions (collisions of every kind, agents
    under way at the end) and LRA* (every agent arrives)."""
    folder = tmp_path_factory.mktemp("replay-pages")
    env = env_config_from_kwargs(map="20_20", num_agents=12, num_dynamic=8, goal_range=None, time_limit=40)
    out = {}
    for name in ("random", "lra_star"):
        played = play(env, load_controller(name, env, seed=5), seed=5, trajectory=True)
        page = save_replay(played.trajectory, folder / f"{name}.html", title=f"{name} test",
                           facts={"policy": name})
        out[name] = (page, played)
    return out


@pytest.fixture(scope="module")
def browser():
    with chromium() as driver:
        yield driver


def cells(positions):
    return [None if p is None else [int(p[0]), int(p[1])] for p in positions]


def test_the_trajectory_is_what_the_world_measured(episodes):
    for _, played in episodes.values():
        trajectory, metrics = played.trajectory, played.metrics
        assert trajectory.steps == metrics.steps
        assert trajectory.success_over_time()[-1] == metrics.success_rate
        counts = trajectory.collision_counts().sum(axis=0)
        assert counts.tolist() == [metrics.collisions_static, metrics.collisions_agent, metrics.collisions_dynamic]
        assert (trajectory.arrival >= 0).sum() == metrics.reached
        assert trajectory.wait_map().sum() == trajectory.waiting_steps().sum()
    assert episodes["random"][1].trajectory.collision_counts().sum() > 0


def test_the_page_loads_with_no_console_error(browser, episodes):
    for page, _ in episodes.values():
        open_page(browser, page)
        assert console_errors(browser) == []
        assert browser.execute_script("return window.replay.errors") == []
        assert browser.find_element(By.ID, "facts").text.startswith("policy:")


def test_the_slider_puts_every_agent_where_the_trajectory_has_it(browser, episodes):
    page, played = episodes["random"]
    trajectory = played.trajectory
    open_page(browser, page)
    slider = browser.find_element(By.ID, "slider")
    assert int(slider.get_attribute("max")) == trajectory.steps
    for t in (0, 1, trajectory.steps // 2, trajectory.steps):
        browser.execute_script("arguments[0].value = arguments[1]; arguments[0].dispatchEvent(new Event('input'))",
                               slider, str(t))
        assert browser.execute_script("return window.replay.step") == t
        expected = [None if row < 0 else [row, col] for row, col in trajectory.agent_pos[t].tolist()]
        assert cells(browser.execute_script("return window.replay.positionsAt(window.replay.step)")) == expected
        assert browser.execute_script("return window.replay.dynamicAt(window.replay.step)") == \
            trajectory.dynamic_pos[t].tolist()
        assert browser.find_element(By.ID, "stepLabel").text == f"step {t} / {trajectory.steps}"
    # single steps with the buttons, as a user clicks them
    browser.find_element(By.ID, "back").click()
    assert browser.execute_script("return window.replay.step") == trajectory.steps - 1
    browser.find_element(By.ID, "forward").click()
    browser.find_element(By.ID, "forward").click()  # clamped at the last step
    assert browser.execute_script("return window.replay.step") == trajectory.steps
    browser.find_element(By.ID, "play").click()  # from the end, play starts over
    browser.execute_script("window.replay.pause()")
    assert 0 <= browser.execute_script("return window.replay.step") < trajectory.steps


def canvas_pixels(browser) -> np.ndarray:
    png = browser.find_element(By.ID, "map").screenshot_as_png
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))


def test_selecting_an_agent_in_the_table_shows_its_path(browser, episodes):
    page, played = episodes["random"]
    trajectory = played.trajectory
    t = 3
    agent = next(i for i in range(trajectory.num_agents)
                 if not trajectory.done()[t, i] and len(trajectory.path_at(i, t)) > 3)
    open_page(browser, page)
    browser.execute_script("window.replay.setStep(arguments[0])", t)
    before = canvas_pixels(browser)
    assert browser.execute_script("return window.replay.selectedPath()") is None
    browser.find_element(By.ID, f"agent-row-{agent}").click()
    assert browser.execute_script("return window.replay.selected") == agent
    assert "selected" in browser.find_element(By.ID, f"agent-row-{agent}").get_attribute("class")
    assert browser.execute_script("return window.replay.selectedPath()") == trajectory.path_at(agent, t).tolist()
    assert browser.execute_script(f"return window.replay.waypointAt({agent}, {t})") == \
        trajectory.waypoints[t, agent].tolist()
    after = canvas_pixels(browser)
    assert (np.abs(after.astype(int) - before.astype(int)).sum(axis=2) > 0).sum() > 50  # path, ring, trail drawn
    assert f"agent {agent}" in browser.find_element(By.ID, "selectedInfo").text
    # the table's numbers are the trajectory's
    row = browser.find_element(By.ID, f"agent-row-{agent}").text.split()
    arrival = int(trajectory.arrival[agent])
    assert row[:3] == [str(agent), str(arrival) if arrival >= 0 else "never",
                       str(int(trajectory.waiting_steps()[agent]))]
    assert row[3:] == [str(int(n)) for n in trajectory.collision_counts()[agent]]


def test_clicking_an_agent_on_the_map_selects_it(browser, episodes):
    page, played = episodes["lra_star"]
    trajectory = played.trajectory
    open_page(browser, page)
    canvas = browser.find_element(By.ID, "map")
    cell_px = browser.execute_script("return window.replay.cellPx")
    row, col = trajectory.agent_pos[0, 4].tolist()
    size = canvas.size
    # selenium offsets are from the element's centre
    browser.execute_script(
        "const c = arguments[0], box = c.getBoundingClientRect();"
        "c.dispatchEvent(new MouseEvent('click', {clientX: box.left + arguments[1], clientY: box.top + arguments[2],"
        " bubbles: true}))", canvas, (col + 0.5) * cell_px, (row + 0.5) * cell_px)
    assert size["width"] == trajectory.shape[1] * cell_px
    assert browser.execute_script("return window.replay.selected") == 4


def test_a_screenshot_is_not_blank(browser, episodes):
    page, played = episodes["lra_star"]
    open_page(browser, page)
    browser.execute_script("window.replay.setStep(2)")
    pixels = canvas_pixels(browser)
    colours = {tuple(c) for c in pixels.reshape(-1, 3)[::7].tolist()}
    assert len(colours) > 8
    for colour in (render.AGENT_RGB, render.OBSTACLE_RGB, render.GOAL_RGB):
        assert (np.abs(pixels.astype(int) - colour).sum(axis=2) < 30).sum() > 20, colour
    whole = np.asarray(Image.open(io.BytesIO(browser.get_screenshot_as_png())).convert("RGB"))
    assert whole.std() > 10


def test_the_page_is_compact_and_self_contained(episodes):
    page, played = episodes["random"]
    text = page.read_text()
    assert "http://" not in text.replace("http://www.w3.org", "") and "https://" not in text
    assert "<script src" not in text and "<link" not in text
    data = page_data(played.trajectory)
    assert json.loads(json.dumps(data)) == data
    # positions as uint16 cell indices, deflated: well under the 2 bytes per coordinate of the raw trajectory
    assert len(text) < 60_000
