"""``afsp traffic``: our stacks against highway-env's IDM + MOBIL on highway-env's own environments.

Each episode: :class:`~afsp.sim.highway_env_world.HighwayEnvWorld` builds highway-env's world for the seed, the
closed loop (:func:`afsp.runtime.run_closed_loop`) drives it with the stack until a collision or the end of
highway-env's ``duration``; every stack gets the same seeds, so the same roads and the same traffic at t = 0
(the traffic then reacts to each ego). Perception is exact here (no noise model): differences are the stacks'.

Per episode (:func:`episode_metrics`): ``collision`` (0/1), ``mean_speed`` [m/s] over the episode,
``distance`` [m] along the road, ``lane_changes_per_km`` (changes of the lane the ego's centre is in, per km
driven) and ``min_ttc`` [s]: the smallest time to collision with any vehicle whose footprint overlaps the ego's
laterally, ahead or behind, while closing (gap / closing speed along x), capped at ``TTC_CAP`` s (no
closing vehicle gives the cap); ``impact`` says how a collision happened (:func:`collision_impact`: the ego's
speed, where the vehicle it touched was and that vehicle's speed), None without one. Per stack
(:func:`summarise`): the mean of each over episodes with a 95 % interval: Student's t for the continuous
metrics, Wilson's score interval for ``collision_rate`` (a proportion; a t interval of 0 collisions in 5 would be
[0, 0]), and ``collisions_standing``, the collisions in which the ego stood (below ``STANDING_SPEED``).

Speeds: highway-env's ego starts at 25 m/s; every stack drives at ``target_speed`` (the IDM ego's target
speed too). The MPC's horizon is a time (H dt = 3 s, 75 m at 25 m/s) and its obstacle slots are raised for
highway traffic (:func:`highway_mpc_config`).
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from scipy import stats

from afsp.control import MPCConfig
from afsp.scenario.model import CONSTANT_VELOCITY, PREDICTIONS
from afsp.sim.highway_env_world import ENV_IDS, EnvConfig, HighwayEnvWorld, Snapshot
from afsp.stacks import StackConfig, make_stack, stack_label
from afsp.stacks.factory import BUILTIN_STACKS, TRAFFIC_STACKS

log = logging.getLogger(__name__)

TRAFFIC_STACK_NAMES = ("afsp", "astar", "mpc", "idm-mobil")
METRICS = ("collision_rate", "mean_speed", "distance", "lane_changes_per_km", "min_ttc")
TTC_CAP = 10.0
"""Per-episode min TTC is capped at this [s]: above it nothing is closing in any useful sense."""
MAX_EPISODES = 200
EGO_LENGTH, EGO_WIDTH = 5.0, 2.0
"""[m] The ego's box in the metrics (highway-env's vehicle)."""
STANDING_SPEED = 0.5
"""[m/s] A collision with the ego slower than this is counted apart (``collisions_standing``): it was struck
where it stood (in highway-env, by a car backing up or one from behind) rather than driving into something."""


def highway_mpc_config(base: MPCConfig = MPCConfig()) -> MPCConfig:
    """The MPC for highway traffic: 8 cars' worth of obstacle slots (3 discs each) instead of 10 discs, since at
    25 m/s the nearest 10 discs may leave out a car within the 75 m horizon, and reference points within the
    ego's reach (``MPCConfig.reachable_reference``: a reference 10-17 m/s slower than the ego turned it across
    the road, docs/mpc.md "High speed"); everything else as given."""
    return replace(base, max_obstacles=max(base.max_obstacles, 24), reachable_reference=True)


@dataclass(frozen=True)
class TrafficConfig:
    """One ``afsp traffic`` measurement."""

    env_id: str = "highway-v0"
    env: EnvConfig = field(default_factory=EnvConfig)
    stacks: tuple[str, ...] = TRAFFIC_STACK_NAMES
    episodes: int = 5
    seed: int = 0
    target_speed: float = 25.0
    mpc: MPCConfig = field(default_factory=lambda: highway_mpc_config())
    prediction: str = CONSTANT_VELOCITY
    """How the planners (A*, AFSP) predict moving vehicles: ``constant-velocity`` or ``lane-following``."""

    def __post_init__(self) -> None:
        if self.env_id not in ENV_IDS:
            raise ValueError(f"--env: expected one of {', '.join(ENV_IDS)}, got {self.env_id!r}")
        if not self.stacks:
            raise ValueError("--stacks: expected at least one stack")
        for name in self.stacks:
            if name not in BUILTIN_STACKS + TRAFFIC_STACKS and ":" not in name:
                raise ValueError(f"--stacks: expected names from {', '.join(TRAFFIC_STACK_NAMES)} or "
                                 f"module:ClassName, got {name!r}")
        if len(set(self.stacks)) != len(self.stacks):
            raise ValueError("--stacks: expected each stack once")
        if not (math.isfinite(self.target_speed) and 0.0 < self.target_speed <= 40.0):
            raise ValueError(f"--target-speed: expected a speed in (0, 40] m/s, got {self.target_speed!r}")
        if self.prediction not in PREDICTIONS:
            raise ValueError(f"--prediction: expected one of {', '.join(PREDICTIONS)}, got {self.prediction!r}")
        if not 1 <= self.episodes <= MAX_EPISODES:
            raise ValueError(f"--episodes: expected 1..{MAX_EPISODES}, got {self.episodes}")
        if not 0 <= self.seed < 2**31 - MAX_EPISODES:
            raise ValueError(f"--seed: expected 0..{2**31 - MAX_EPISODES - 1}, got {self.seed}")


def episode_metrics(history: Sequence[Snapshot], lane_width: float, collided: bool) -> dict:
    """The metrics of one episode from the world's per-step snapshots (module docstring)."""
    ego = np.array([(s.ego.x, s.ego.y, s.ego.psi, s.ego.v) for s in history])
    distance = float(ego[-1, 0] - ego[0, 0])
    lanes = np.rint(ego[:, 1] / lane_width).astype(int)
    changes = int(np.count_nonzero(np.diff(lanes)))
    min_ttc = TTC_CAP
    for snap in history:
        e = snap.ego
        ve = e.v * math.cos(e.psi)
        for o in snap.objects:
            if abs(o.y - e.y) >= 0.5 * (EGO_WIDTH + o.width):  # no lateral overlap
                continue
            vo = o.speed * math.cos(o.heading)
            dx = o.x - e.x
            gap = abs(dx) - 0.5 * (EGO_LENGTH + o.length)
            closing = (ve - vo) if dx > 0 else (vo - ve)
            if closing > 1e-6:
                min_ttc = min(min_ttc, max(gap, 0.0) / closing)
    return {"collision": int(collided), "mean_speed": float(ego[:, 3].mean()), "distance": distance,
            "lane_changes": changes, "lane_changes_per_km": changes / max(distance / 1000.0, 1e-3),
            "min_ttc": min_ttc, "time": float(history[-1].time),
            "impact": collision_impact(history[-1]) if collided else None}


def collision_impact(snap: Snapshot) -> dict | None:
    """How a collision happened, from the last snapshot: the ego's speed, and the vehicle nearest to it (the
    smallest gap between the two boxes along the road's axes, the ego's ``EGO_LENGTH`` x ``EGO_WIDTH``: the one
    it touches): where it was (``ahead``, ``behind``, ``beside``: no more than half a car length off along x) and
    its speed along the road (negative: backing up, as highway-env's IDM cars do when a queue closes up: their
    speed may go down to −40 m/s). None when nothing was observed."""
    e = snap.ego
    if not snap.objects:
        return None
    other = min(snap.objects, key=lambda o: max(abs(o.x - e.x) - 0.5 * (EGO_LENGTH + o.length),
                                                 abs(o.y - e.y) - 0.5 * (EGO_WIDTH + o.width)))
    dx = other.x - e.x
    where = "beside" if abs(dx) <= 0.5 * other.length else "ahead" if dx > 0 else "behind"
    return {"ego_speed": float(e.v), "other": where, "other_speed": float(other.speed * math.cos(other.heading)),
            "dx": float(dx), "dy": float(other.y - e.y)}


def run_episode(stack_name: str, seed: int, config: TrafficConfig, record_frames: bool = False):
    """One episode of one stack: (metrics, trace)."""
    from afsp.runtime import RunConfig, run_closed_loop
    from afsp.runtime.closed_loop import NoiseModel

    stack = make_stack(StackConfig(stack_name))
    driver = getattr(stack, "ego_driver", "external")
    world = HighwayEnvWorld(config.env_id, config.env, ego_driver=driver, target_speed=config.target_speed,
                            render=record_frames, prediction=config.prediction)
    try:
        scenario = world.build(seed)
        if hasattr(stack, "attach"):
            stack.attach()
        run = RunConfig(stack=StackConfig(stack_name), seed=seed, max_time=world.duration,
                        noise=NoiseModel.none(), mpc=config.mpc, record_frames=record_frames, frame_every=2)
        trace = run_closed_loop(scenario, run, simulator=world, stack=stack)
        metrics = episode_metrics(world.history, scenario.road.lane_width, trace.collided)
    finally:
        world.close()
    metrics.update({"stack": stack_name, "seed": seed, "wall_s": trace.wall_s,
                    "mpc_ms_median": float(np.median(trace.mpc_ms)) if trace.mpc_ms.size else None})
    return metrics, trace


def _t_interval(values: np.ndarray) -> tuple[float, float] | tuple[None, None]:
    """Student's t 95 % interval of the mean; None for a single episode (no spread to estimate)."""
    if values.size < 2:
        return None, None
    if np.allclose(values, values[0]):
        return float(values.mean()), float(values.mean())
    low, high = stats.t.interval(0.95, values.size - 1, loc=values.mean(), scale=stats.sem(values))
    return float(low), float(high)


def summarise(episodes: Sequence[dict]) -> dict:
    """Mean and 95 % interval of each metric over a stack's episodes (module docstring)."""
    n = len(episodes)
    collisions = sum(e["collision"] for e in episodes)
    ci = stats.binomtest(collisions, n).proportion_ci(0.95, method="wilson")
    standing = sum(1 for e in episodes if (e.get("impact") or {}).get("ego_speed", math.inf) < STANDING_SPEED)
    out: dict = {"episodes": n, "collisions": collisions, "collisions_standing": standing,
                 "collision_rate": {"mean": collisions / n, "ci95": [float(ci.low), float(ci.high)],
                                    "interval": "wilson"}}
    for key in METRICS[1:]:
        values = np.array([e[key] for e in episodes], dtype=float)
        out[key] = {"mean": float(values.mean()), "ci95": list(_t_interval(values)), "interval": "t"}
    return out


def run_traffic(config: TrafficConfig, out: Path | None = None, gif: bool = True,
                progress: Callable[[int, int], None] | None = None) -> dict:
    """Every stack on the same ``episodes`` seeds (``seed``, ``seed + 1``, ...), seed by seed, so that a sweep cut
    short still compares the stacks on the same seeds. With ``out``: each episode's metrics are appended to
    ``episodes.jsonl`` as it ends (:func:`result_from_jsonl` summarises a partial file), a GIF of the first
    episode per stack, the figure and ``traffic.json`` are written there."""
    import json

    started = time.perf_counter()
    seeds = [config.seed + k for k in range(config.episodes)]
    per_stack: dict[str, list[dict]] = {name: [] for name in config.stacks}
    gifs: dict[str, str] = {}
    jsonl = None
    if out is not None:
        jsonl = out / "episodes.jsonl"
        jsonl.write_text("", encoding="utf-8")
    done = 0
    for k, seed in enumerate(seeds):
        for name in config.stacks:
            record = gif and out is not None and k == 0
            metrics, trace = run_episode(name, seed, config, record_frames=record)
            per_stack[name].append(metrics)
            if record and trace.frames:
                from afsp.experiments.video import write_gif

                path = out / f"{name.replace(':', '_')}.gif"
                times = [0.2 * i for i in range(len(trace.frames))]
                write_gif(trace.frames, path, fps=10.0, times=times, overlays=trace.ego_driver == "external",
                          title=f"{stack_label(name)} on {config.env_id}, seed {seed}")
                gifs[name] = str(path)
            if jsonl is not None:
                with jsonl.open("a", encoding="utf-8") as fh:
                    fh.write(json.dumps(metrics, default=float) + "\n")
            done += 1
            if progress is not None:
                progress(done, len(seeds) * len(config.stacks))
    result = assemble(config.env_id, config.env.model_dump(exclude_none=True), config.target_speed, per_stack,
                      config.prediction)
    result.update({"wall_s": time.perf_counter() - started, "gifs": gifs})
    if out is not None:
        result["figure"] = str(save_traffic_figure(out / "traffic.png", result))
        (out / "traffic.json").write_text(json.dumps(result, indent=2, default=float) + "\n", encoding="utf-8")
    return result


def assemble(env_id: str, env_config: dict, target_speed: float, per_stack: dict[str, list[dict]],
             prediction: str = CONSTANT_VELOCITY) -> dict:
    """The result of a sweep from its episodes per stack."""
    seeds = sorted({e["seed"] for rows in per_stack.values() for e in rows})
    summary = {name: summarise(rows) for name, rows in per_stack.items() if rows}
    return {"env": env_id, "config": env_config, "seeds": seeds, "target_speed": target_speed,
            "prediction": prediction, "stacks": list(per_stack), "summary": summary, "episodes": per_stack,
            "target": target_check(summary)}


def result_from_jsonl(path: Path, env_id: str, env_config: dict, target_speed: float,
                      prediction: str = CONSTANT_VELOCITY) -> dict:
    """The result of a sweep cut short, on the seeds every stack finished (``episodes.jsonl`` of
    :func:`run_traffic`)."""
    import json

    rows = [json.loads(line) for line in path.read_text(encoding="utf-8").splitlines() if line.strip()]
    stacks = list(dict.fromkeys(r["stack"] for r in rows))
    common = set.intersection(*({r["seed"] for r in rows if r["stack"] == s} for s in stacks)) if stacks else set()
    per_stack = {s: [r for r in rows if r["stack"] == s and r["seed"] in common] for s in stacks}
    return assemble(env_id, env_config, target_speed, per_stack, prediction)


def target_check(summary: dict) -> dict:
    """The issue's target: AFSP's collision rate <= IDM-MOBIL's and its mean speed >= IDM-MOBIL's (on the means)."""
    if "afsp" not in summary or "idm-mobil" not in summary:
        return {}
    a, b = summary["afsp"], summary["idm-mobil"]
    return {"collision_rate_le_idm_mobil": a["collision_rate"]["mean"] <= b["collision_rate"]["mean"],
            "mean_speed_ge_idm_mobil": a["mean_speed"]["mean"] >= b["mean_speed"]["mean"]}


def config_label(result: dict) -> str:
    """The highway-env keys of a result and the planners' prediction, for titles."""
    keys = ", ".join(f"{k}={v}" for k, v in result["config"].items()) or "default config"
    return f"{keys}; prediction {result.get('prediction', CONSTANT_VELOCITY)}"


def save_traffic_figure(path: Path, result: dict) -> Path:
    """One panel per metric: each stack's mean with its 95 % interval and the episodes as dots."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(result["summary"])
    fig, axes = plt.subplots(1, len(METRICS), figsize=(3.2 * len(METRICS), 3.4))
    units = {"collision_rate": "", "mean_speed": " [m/s]", "distance": " [m]", "lane_changes_per_km": " [1/km]",
             "min_ttc": f" [s] (cap {TTC_CAP:g})"}
    for ax, key in zip(axes, METRICS, strict=True):
        for i, name in enumerate(names):
            s = result["summary"][name][key]
            lo, hi = s["ci95"]
            ax.bar(i, s["mean"], color=f"C{i}", alpha=0.6)
            if lo is not None and math.isfinite(lo):
                ax.errorbar(i, s["mean"], yerr=[[s["mean"] - lo], [hi - s["mean"]]], color="k", capsize=4)
            per = [e["collision" if key == "collision_rate" else key] for e in result["episodes"][name]]
            ax.scatter(np.full(len(per), i) + np.linspace(-0.15, 0.15, len(per)), per, s=10, color="k", zorder=3)
        ax.set_xticks(range(len(names)), [stack_label(n) for n in names], rotation=20)
        ax.set_title(key + units[key], fontsize=9)
    fig.suptitle(f"{result['env']} ({config_label(result)}), seeds {result['seeds'][0]}..{result['seeds'][-1]}; "
                 "bars: mean, whiskers: 95 % interval (t; Wilson for collisions), dots: episodes", fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
