"""Rendering: real (not black) frames, overlays that change pixels, and no effect on the simulation."""

from __future__ import annotations

import numpy as np
import pytest

from afsp.scenario import Control, load_scenario
from afsp.sim import HighwaySimulator, Overlay


def test_a_rendered_frame_is_an_rgb_image_with_content(backend) -> None:
    backend.reset(load_scenario("paper-s1"), seed=0)
    frame = backend.render()
    assert frame.shape == (300, 1200, 3) and frame.dtype == np.uint8
    colours = np.unique(frame.reshape(-1, 3), axis=0)
    assert len(colours) >= 4  # road, lane lines, obstacles, ego at least
    assert frame.mean() > 20  # not black


def test_overlays_change_pixels_where_they_are_drawn(backend) -> None:
    state = backend.reset(load_scenario("paper-s1"), seed=0)
    plain = backend.render()
    ahead = np.array([[state.ego.x + 2.0, 1.5], [state.ego.x + 12.0, 1.5], [state.ego.x + 20.0, 4.5]])
    dot = Overlay(ahead[:1] + [0, -1.0], (0, 255, 255), 6)
    marked = backend.render([Overlay(ahead, (255, 0, 255), 3), dot])
    changed = np.any(plain != marked, axis=2)
    assert changed.sum() > 3 * 200  # a 3 px wide line about 20 m = 400 px long, minus overlaps
    assert np.all(marked[changed].max(axis=0) >= 250)
    assert np.any(np.all(marked == (255, 0, 255), axis=2))
    # the line runs from left of the frame's middle towards upper right: +y is up in the picture
    rows, cols = np.nonzero(np.all(marked == (255, 0, 255), axis=2))
    assert rows[cols.argmax()] < rows[cols.argmin()]


def test_rendering_does_not_change_the_simulation(make_scenario) -> None:
    scenario = make_scenario([{"category": "vehicle", "x": 25.0, "lane": 1, "length": 4.5, "width": 1.8}])
    controls = [Control(0.2, 0.05 * (-1) ** (k // 10)) for k in range(60)]
    rendered, plain = HighwaySimulator(), HighwaySimulator()
    rendered.reset(scenario, 3)
    plain.reset(scenario, 3)
    for k, control in enumerate(controls):
        a, b = rendered.step(control), plain.step(control)
        if k % 7 == 0:
            rendered.render()
        assert a == b


def test_close_then_render_again_works() -> None:
    sim = HighwaySimulator()
    sim.reset(load_scenario("paper-s2"), seed=0)
    first = sim.render()
    sim.close()
    sim.reset(load_scenario("paper-s2"), seed=0)
    assert np.array_equal(first, sim.render())


def test_overlay_rejects_malformed_input() -> None:
    with pytest.raises(ValueError, match="Overlay.points"):
        Overlay(np.zeros((3, 3)))
    with pytest.raises(ValueError, match="Overlay.color"):
        Overlay(np.zeros((2, 2)), (300, 0, 0))
    with pytest.raises(ValueError, match="Overlay.width"):
        Overlay(np.zeros((2, 2)), width=0)
