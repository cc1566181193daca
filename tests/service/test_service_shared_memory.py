"""Several vehicles share one service's refinement memory: a scene saved by one warm-starts another, and
concurrent writes all land."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

from afsp.planning.refinement import Memory
from afsp.scenario import load_scenario
from afsp.service.client import CloudClient


def test_a_scene_saved_by_one_vehicle_warm_starts_another(memory_service):
    scene = load_scenario("refine-case")
    nearby = scene.with_changes(name="refine-case-shifted", ego=scene.ego.model_copy(update={"x": scene.ego.x + 1.0}))
    with CloudClient(memory_service.url) as first, CloudClient(memory_service.url) as second:
        cold = second.refine(nearby, max_retries=0).value.outcome  # before anyone saved: θ0
        saved = first.refine(scene).value.outcome
        warm = second.refine(nearby).value.outcome
    assert cold.warm_start["source"] == "default"
    assert saved.accepted and saved.saved and saved.warm_start["source"] == "default"
    assert warm.warm_start["source"] == "memory"
    assert warm.warm_start["neighbour"]["id"] == saved.saved_id
    assert warm.trials[0].theta == saved.theta != cold.trials[0].theta


def test_concurrent_writes_from_many_vehicles_all_land(memory_service, tmp_path):
    scene = load_scenario("refine-case")
    variants = [scene.with_changes(name=f"vehicle-{k}", ego=scene.ego.model_copy(update={"x": scene.ego.x + 0.5 * k}))
                for k in range(8)]

    def vehicle(variant):
        with CloudClient(memory_service.url) as c:
            return c.refine(variant).value.outcome

    with ThreadPoolExecutor(max_workers=8) as pool:
        outcomes = list(pool.map(vehicle, variants))
    ids = [o.saved_id for o in outcomes if o.saved]
    assert len(ids) == sum(o.accepted for o in outcomes) >= 6
    assert len(set(ids)) == len(ids)
    stored = Memory.open(memory_service.config.memory).rows()
    assert sorted(r.id for r in stored) == sorted(ids)
    assert {r.scene for r in stored} == {o.scene for o in outcomes if o.saved}
