"""afsp traffic: the per-episode metrics (hand-computed), the intervals, the idm-mobil stack, the CLI end to end."""

from __future__ import annotations

import json
import subprocess
import sys

import imageio.v3 as iio
import numpy as np
import pytest

from afsp.experiments.traffic import TTC_CAP, TrafficConfig, episode_metrics, summarise
from afsp.scenario.state import ObjectState, VehicleState
from afsp.sim.highway_env_world import Snapshot
from afsp.stacks import StackConfig, make_stack

TINY = '{"lanes_count": 2, "vehicles_count": 3, "duration": 1.5}'


def car(ident, x, y, speed):
    return ObjectState(ident, "vehicle", x, y, 0.0, speed, 5.0, 2.0)


def test_episode_metrics_by_hand():
    history = [
        # ahead in the lane: gap 30 - 5 = 25 m closing at 10 m/s -> 2.5 s; one lane over (4 m): ignored
        Snapshot(0.0, VehicleState(0.0, 0.0, 0.0, 20.0), (car(0, 30.0, 0.0, 10.0), car(1, 8.0, 4.0, 0.0))),
        # behind: gap 20 - 5 = 15 m, closing at 30 - 20 = 10 m/s -> 1.5 s
        Snapshot(0.1, VehicleState(2.0, 4.0, 0.0, 20.0), (car(2, -18.0, 4.0, 30.0),)),
        Snapshot(0.2, VehicleState(4.0, 4.0, 0.0, 20.0), ()),
        Snapshot(0.3, VehicleState(1000.0, 0.0, 0.0, 40.0), ()),
    ]
    m = episode_metrics(history, 4.0, collided=False)
    assert m["min_ttc"] == pytest.approx(1.5)
    assert m["lane_changes"] == 2 and m["distance"] == pytest.approx(1000.0)
    assert m["lane_changes_per_km"] == pytest.approx(2.0)
    assert m["mean_speed"] == pytest.approx(25.0) and m["collision"] == 0


def test_a_collision_records_how_it_happened_and_a_standing_ego_is_counted_apart():
    # The ego stands; a car 5 m ahead backs into it at 1.5 m/s (a highway-env IDM car behind a closed-up queue),
    # another is 4 m over in the next lane.
    standing = Snapshot(2.0, VehicleState(100.0, 4.0, 0.0, 0.0), (car(0, 105.0, 4.0, -1.5), car(1, 101.0, 8.0, 20.0)))
    impact = episode_metrics([standing, standing], 4.0, collided=True)["impact"]
    assert impact == {"ego_speed": 0.0, "other": "ahead", "other_speed": -1.5, "dx": 5.0, "dy": 0.0}
    # Driving into the back of a slower car beside it on the right (1 m off along x: beside, half a car is 2.5 m).
    rear_end = Snapshot(2.0, VehicleState(100.0, 4.0, 0.0, 20.0), (car(0, 101.0, 2.0, 10.0),))
    moving = episode_metrics([rear_end, rear_end], 4.0, collided=True)
    assert moving["impact"]["other"] == "beside" and moving["impact"]["ego_speed"] == 20.0
    assert episode_metrics([rear_end, rear_end], 4.0, collided=False)["impact"] is None
    quiet = {"collision": 0, "mean_speed": 20.0, "distance": 1.0, "lane_changes_per_km": 0.0, "min_ttc": 2.0,
             "impact": None}
    struck = dict(quiet, collision=1, impact=impact)
    crashed = dict(quiet, collision=1, impact=moving["impact"])
    s = summarise([quiet, struck, crashed])
    assert s["collisions"] == 2 and s["collisions_standing"] == 1


def test_nothing_closing_gives_the_cap():
    history = [Snapshot(0.0, VehicleState(0.0, 0.0, 0.0, 20.0), (car(0, 30.0, 0.0, 25.0),))] * 2
    assert episode_metrics(history, 4.0, collided=True)["min_ttc"] == TTC_CAP


def test_intervals_t_and_wilson_by_hand():
    episodes = [{"collision": 0, "mean_speed": v, "distance": 1.0, "lane_changes_per_km": 0.0, "min_ttc": 2.0}
                for v in (1.0, 2.0, 3.0)]
    s = summarise(episodes)
    # t: mean 2, standard error 1 / sqrt(3), t(0.975, 2) = 4.3027 -> +- 2.4841
    assert s["mean_speed"]["ci95"] == pytest.approx([2.0 - 2.4841, 2.0 + 2.4841], abs=1e-3)
    # Wilson, 0 of 3: upper = z^2 / (n + z^2) = 3.8415 / 6.8415 = 0.5615
    assert s["collision_rate"]["mean"] == 0.0
    assert s["collision_rate"]["ci95"] == pytest.approx([0.0, 0.5615], abs=1e-3)
    assert s["min_ttc"]["ci95"] == [2.0, 2.0]  # no spread, no interval


@pytest.mark.parametrize(("kwargs", "field"), [
    ({"stacks": ("mpc", "mpc")}, "--stacks"), ({"stacks": ("x",)}, "--stacks"), ({"episodes": 0}, "--episodes"),
    ({"env_id": "merge-v0"}, "--env"), ({"target_speed": 90.0}, "--target-speed"),
    ({"prediction": "kalman"}, "--prediction")])
def test_traffic_config_is_checked(kwargs, field):
    with pytest.raises(ValueError, match=field):
        TrafficConfig(**kwargs)


def test_idm_mobil_is_registered_but_refuses_other_worlds():
    stack = make_stack(StackConfig("idm-mobil"))
    assert stack.name == "idm-mobil" and not stack.slow
    with pytest.raises(ValueError, match="idm-mobil"):
        stack.setup(None)


def afsp(*args, timeout=600):
    return subprocess.run([sys.executable, "-m", "afsp.cli.main", *args], capture_output=True, text=True,
                          timeout=timeout)


def test_cli_end_to_end(tmp_path):
    result = afsp("traffic", "--config", TINY, "--stacks", "mpc,idm-mobil", "--episodes", "2", "--seed", "4",
                  "--out", str(tmp_path), "--json")
    assert result.returncode == 0, result.stderr
    data = json.loads(result.stdout)
    assert data["seeds"] == [4, 5] and data["stacks"] == ["mpc", "idm-mobil"]
    for name in ("mpc", "idm-mobil"):
        s = data["summary"][name]
        assert s["episodes"] == 2
        for key in ("collision_rate", "mean_speed", "distance", "lane_changes_per_km", "min_ttc"):
            lo, hi = s[key]["ci95"]
            assert lo <= s[key]["mean"] <= hi
        assert 15.0 < s["mean_speed"]["mean"] < 35.0  # highway speeds, started at 25 m/s
        assert iio.imread(tmp_path / f"{name}.gif", index=None).shape[0] >= 5
    assert (tmp_path / "traffic.png").stat().st_size > 10_000
    assert json.loads((tmp_path / "traffic.json").read_text())["summary"] == data["summary"]


def test_cli_prediction_reaches_the_planner_and_the_record(tmp_path):
    result = afsp("traffic", "--config", TINY, "--stacks", "astar", "--episodes", "1", "--no-gif",
                  "--prediction", "lane-following", "--out", str(tmp_path), "--json")
    assert result.returncode == 0, result.stderr
    assert json.loads(result.stdout)["prediction"] == "lane-following"
    table = afsp("traffic", "--config", TINY, "--stacks", "idm-mobil", "--episodes", "1", "--no-gif",
                 "--out", str(tmp_path / "t"))
    assert "prediction constant-velocity" in table.stdout


def test_cli_table(tmp_path):
    result = afsp("traffic", "--config", TINY, "--stacks", "idm-mobil", "--episodes", "1", "--no-gif",
                  "--out", str(tmp_path))
    assert result.returncode == 0, result.stderr
    assert "IDM-MOBIL" in result.stdout and "collision_rate" in result.stdout


@pytest.mark.parametrize(("args", "message"), [
    (["--config", '{"vehicle_count": 3}'], "--config.vehicle_count: unknown key"),
    (["--config", '{"duration": 0}'], "--config.duration"),
    (["--config", "nope"], "--config: expected a JSON object"),
    (["--stacks", "mpc,rocket"], "--stacks"),
    (["--env", "parking-v0"], "--env"),
    (["--target-speed", "80"], "--target-speed"),
    (["--prediction", "kalman"], "--prediction"),
])
def test_cli_bad_input_is_one_line_exit_2(tmp_path, args, message):
    result = afsp("traffic", *args, "--out", str(tmp_path / "o"))
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0] and "Traceback" not in result.stderr


def test_afsp_run_refuses_idm_mobil():
    result = afsp("run", "--scenario", "paper-s1", "--method", "idm-mobil", "--json")
    assert result.returncode == 2 and "idm-mobil" in result.stderr


def test_one_episode_has_no_t_interval():
    s = summarise([{"collision": 1, "mean_speed": 20.0, "distance": 1.0, "lane_changes_per_km": 0.0,
                    "min_ttc": 2.0}])
    assert s["mean_speed"]["ci95"] == [None, None]  # one value has no spread to estimate
    assert s["collision_rate"]["mean"] == 1.0 and s["collision_rate"]["ci95"][1] == 1.0


@pytest.mark.parametrize("stack", ["idm-mobil", "mpc"])
def test_only_a_stack_the_mpc_drives_has_the_mpc_drawn_on_its_frames(stack, monkeypatch, tmp_path):
    # idm-mobil's ego is highway-env's IDMVehicle: the MPC still runs but its command is ignored, so neither its
    # reference nor its prediction may be drawn (they were, in red and blue, on every frame).
    from afsp.experiments.traffic import run_episode
    from afsp.experiments.video import PREDICTION_RGB, write_gif
    from afsp.sim.highway_env_world import HighwayEnvWorld, parse_env_config

    drawn = []
    render = HighwayEnvWorld.render

    def spy(self, overlays=()):
        drawn.append([tuple(o.color) for o in overlays])
        return render(self, overlays)

    monkeypatch.setattr(HighwayEnvWorld, "render", spy)
    config = TrafficConfig(env=parse_env_config(TINY), stacks=(stack,), episodes=1, seed=3)
    _, trace = run_episode(stack, 3, config, record_frames=True)
    assert len(drawn) == len(trace.frames) >= 5
    if stack == "idm-mobil":
        assert trace.ego_driver == "idm-mobil" and all(colors == [] for colors in drawn)
    else:
        assert trace.ego_driver == "external" and all(PREDICTION_RGB in colors for colors in drawn)
    # and the GIF's legend names the MPC's lines only where they are drawn
    frame = np.zeros((60, 400, 3), dtype=np.uint8)
    for overlays in (True, False):
        gif = iio.imread(write_gif([frame], tmp_path / f"{overlays}.gif", title="t", overlays=overlays),
                         index=None)
        header = gif[0, :48].reshape(-1, 3).astype(int)
        red = np.all(np.abs(header - np.array(PREDICTION_RGB)) <= 8, axis=1).sum()
        assert (red > 0) == overlays


def test_the_table_names_each_collision(capsys):
    from afsp.cli.traffic import print_traffic
    from afsp.experiments.traffic import assemble

    row = {"collision": 0, "mean_speed": 20.0, "distance": 700.0, "lane_changes_per_km": 0.0, "min_ttc": 3.0,
           "time": 40.0, "seed": 7, "impact": None}
    struck = dict(row, collision=1, seed=8, time=23.5,
                  impact={"ego_speed": 0.0, "other": "ahead", "other_speed": -1.45, "dx": 5.0, "dy": 0.0})
    print_traffic(assemble("highway-v0", {"vehicles_density": 2}, 25.0, {"mpc": [row, struck]}))
    out = capsys.readouterr().out
    assert "collision: MPC, seed 8, t = 23.5 s: ego at 0.0 m/s, the vehicle ahead at -1.4 m/s" in out
    assert "seed 7" not in out
