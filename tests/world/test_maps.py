"""Maps: bundled paper maps, MovingAI parsing, random and ASCII maps, and their errors."""

from __future__ import annotations

import numpy as np
import pytest

from mapper_pbt.errors import MapError
from mapper_pbt.world.maps import bundled_names, from_ascii, load_map, parse_movingai, random_map


@pytest.mark.parametrize("name, shape", [("20_20", (20, 20)), ("32_32", (32, 32)), ("60_65_hard", (60, 65)),
                                         ("60_65_easy", (60, 65)), ("120_130", (120, 130))])
def test_bundled_paper_maps_have_their_sizes(name, shape):
    assert name in bundled_names()
    grid = load_map(name)
    assert grid.obstacles.shape == shape and grid.obstacles.dtype == bool


def test_obstacle_shares_match_the_maps_readme():
    assert load_map("32_32").obstacles.mean() == pytest.approx(0.161, abs=0.002)
    assert load_map("60_65_hard").obstacles.mean() == pytest.approx(0.262, abs=0.002)


def test_movingai_rows_are_y_and_characters_are_x(tmp_path):
    text = "type octile\nheight 2\nwidth 3\nmap\n..@\n@..\n"
    grid = parse_movingai(text, "t")
    assert grid.obstacles.tolist() == [[False, False, True], [True, False, False]]
    path = tmp_path / "t.map"
    path.write_text(text)
    assert np.array_equal(load_map(str(path)).obstacles, grid.obstacles)


def test_random_maps_are_seeded_and_may_be_rectangular():
    a, b = random_map(7, 11, 0.3, seed=1), random_map(7, 11, 0.3, seed=1)
    assert a.obstacles.shape == (7, 11) and np.array_equal(a.obstacles, b.obstacles)
    assert not np.array_equal(a.obstacles, random_map(7, 11, 0.3, seed=2).obstacles)


def test_ascii_markers():
    grid = from_ascii("""
        A.@
        .a.
    """)
    assert grid.markers == {"A": [(0, 0)], "a": [(1, 1)]}
    assert grid.obstacles[0, 2] and not grid.obstacles[0, 0]


@pytest.mark.parametrize("text, words", [
    ("type octile\nheight 2\nwidth 3\nmap\n..\n", "rows"),
    ("type octile\nwidth 3\nmap\n...\n", "height"),
    ("type octile\nheight 1\nwidth 2\nmap\n@@\n", "no free cell"),
    ("type octile\nheight 1\nwidth 2\nmap\n.?\n", "unknown character"),
])
def test_bad_maps_are_clear_errors(text, words):
    with pytest.raises(MapError, match=words):
        parse_movingai(text, "bad")


def test_unknown_map_name_lists_the_bundled_maps():
    with pytest.raises(MapError, match="20_20"):
        load_map("nowhere")
