"""Scene features: hand-checked values on the case study, and similar scenes are nearer than different ones."""

from __future__ import annotations

import pytest

from afsp.planning.refinement import scene_features
from afsp.scenario import load_scenario


def test_case_study_features_count_obstacles_per_lane_and_band():
    f = scene_features(load_scenario("refine-case")).values
    # Vehicles block the route lane (1) from x = 18 m (band 0-20) and x = 45 m (band 40-60); the third vehicle
    # blocks the lane to the left from x = 66 m (band 60+). The props at the road edge block no cell.
    assert f["n_+0_0"] == 1 and f["n_+0_2"] == 1 and f["n_+1_3"] == 1
    assert sum(v for k, v in f.items() if k.startswith("n_")) == 3
    assert f["first_gap"] == pytest.approx(18.0)
    assert f["lanes"] == 3 and f["road_width"] == pytest.approx(9.0) and f["start_offset"] == 0
    assert f["blocked_frac_-1"] == 0.0


def test_similar_scenes_are_nearer_than_different_ones():
    case = scene_features(load_scenario("refine-case"))
    assert case.distance(case) == 0.0
    s1 = scene_features(load_scenario("paper-s1"))  # the same layout with one car 1 m further
    s2 = scene_features(load_scenario("paper-s2"))  # enlarged radii and a shifted map: more cells blocked
    assert case.distance(s1) < case.distance(s2)
    assert case.distance(s1) < 1.0 < case.distance(s2)
