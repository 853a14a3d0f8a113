"""The declutter task: the target rule, the three ways a round ends (driven by a scripted attempt
in a real settled scene), GSR/DR with Wilson intervals, and resuming from the round log."""
from __future__ import annotations

import json

import numpy as np
import pytest

from grasping.benchmark import wilson_interval
from grasping.declutter import (FIT_SIDE_M, DeclutterConfig, SeenObject, TargetRule, declutter, fits_gripper,
                                instance_pool, look, overview_poses, rank_targets, round_seed, run_round,
                                summarize_rounds, why_not_target)
from grasping.estimators import OracleEstimator
from grasping.scene import default_cache_dir
from grasping.types import EpisodeResult, Reason
from sim.geometry import make_transform
from sim.scene import ClutterConfig

BASE = make_transform(np.eye(3), np.array([-0.45, 0.0, 0.0]))
# Three objects, one in two toppled: small enough to settle in well under a second.
SMALL = DeclutterConfig(objects=3, clutter=ClutterConfig(x_range=(-0.05, 0.20), y_range=(-0.2, 0.2),
                                                         toppled_fraction=0.5))


def seen(index: int, pixels: int, x: float, y: float = 0.0) -> SeenObject:
    return SeenObject(index, pixels, np.array([x, y, 0.03]))


# The target rule ------------------------------------------------------------------------------


def test_target_rule_ranks_reachable_objects_by_visible_pixels():
    objs = [seen(0, 900, 0.05), seen(1, 2500, 0.10), seen(2, 1600, 0.0, 0.15)]
    assert rank_targets(objs, BASE) == [1, 2, 0]


def test_target_rule_drops_what_is_out_of_reach_barely_seen_or_without_points():
    rule = TargetRule(min_visible_pixels=150, reach=(0.25, 0.75))
    objs = [seen(0, 5000, 0.40),  # 0.85 m from the base: out of reach, however visible
            seen(1, 100, 0.05),  # below the pixel floor
            seen(2, 3000, -0.30),  # 0.15 m from the base: too close
            SeenObject(3, 4000, np.full(3, np.nan)),  # a mask with no valid depth
            seen(4, 800, 0.10)]
    assert rank_targets(objs, BASE, rule) == [4]
    assert rank_targets([], BASE, rule) == []


def test_the_target_rule_says_why_it_passes_over_an_object():
    rule = TargetRule(min_visible_pixels=150, reach=(0.25, 0.75))
    assert why_not_target(seen(0, 5000, 0.40), BASE, rule) == "out_of_reach"
    assert why_not_target(seen(1, 100, 0.05), BASE, rule) == "few_pixels"
    assert why_not_target(SeenObject(2, 4000, np.full(3, np.nan)), BASE, rule) == "no_depth"
    assert why_not_target(seen(3, 800, 0.10), BASE, rule) is None


def test_declutter_boxes_fit_the_gripper_in_every_resting_pose():
    from sim.categories import instance_ids
    from sim.categories.registry import generate

    def middle_side(category, i):
        return float(np.sort(np.diff(generate(category, int(i)).bounds(), axis=0).ravel())[1])

    config = DeclutterConfig(num_instances=6)
    pool = instance_pool("box", config)
    assert len(pool) == 6 and all(middle_side("box", i) <= FIT_SIDE_M for i in pool)
    # The plain pool is the split's prefix; the fitting one skips the boxes too wide lying flat.
    plain = instance_pool("box", DeclutterConfig(num_instances=6, fit_gripper=False))
    assert list(plain) == list(instance_ids("test", 6))
    skipped = [i for i in instance_ids("test", 200) if i < pool[-1] and i not in pool]
    assert skipped and all(not fits_gripper("box", i) and middle_side("box", i) > FIT_SIDE_M for i in skipped)
    # Bottles, cans, mugs and bowls always leave a graspable side: their pools are the prefix.
    assert list(instance_pool("mug", config)) == list(instance_ids("test", 6))


def test_target_rule_breaks_ties_nearest_the_base_first():
    assert rank_targets([seen(0, 1000, 0.15), seen(1, 1000, 0.0), seen(2, 1000, 0.05)], BASE) == [1, 2, 0]


# The round ------------------------------------------------------------------------------------


class Scripted:
    """An attempt that plans (or not) and succeeds or fails by a script, recording what it saw."""

    def __init__(self, outcomes: list[str | None]):
        self.outcomes = list(outcomes)  # "ok", "fail", or None: no plan found
        self.calls: list[dict] = []

    def __call__(self, scene, estimator, seed, config, planner, observer, mask_errors):
        outcome = self.outcomes.pop(0) if self.outcomes else None
        self.calls.append({"body": scene.world.object.body_id, "objects": len(scene.world.objects),
                           "category": scene.spec.name, "mask_errors": mask_errors.enabled,
                           "prior_obstacles": len(scene.prior_obstacles)})
        if outcome is None:
            return EpisodeResult(False, Reason.NO_GRASP, seed, detail="scripted: no plan")
        observer.on_plan(None)
        if outcome == "ok":
            return EpisodeResult(True, Reason.SUCCESS, seed, detail="scripted")
        return EpisodeResult(False, Reason.SLIP, seed, detail="scripted slip")


def oracle(category: str) -> OracleEstimator:
    return OracleEstimator()


def small_round(script: Scripted, index: int = 0):
    return run_round(index, 3, oracle, config=SMALL, attempt_fn=script)


def test_round_ends_when_the_table_is_clear_and_each_view_lacks_the_removed_objects():
    script = Scripted(["ok"] * 10)
    line = small_round(script)
    n = len(line["placed"])
    assert n >= 2
    assert line["end"] == "clear"
    assert sorted(line["removed"]) == list(range(n)) and len(line["attempts"]) == n
    assert [c["objects"] for c in script.calls] == list(range(n, 0, -1))  # one fewer in the world each time
    assert len({c["body"] for c in script.calls}) == n  # never the same object twice
    assert all(c["mask_errors"] for c in script.calls)  # every view through the mask-error model
    # The overview's obstacle points go with each attempt: the others while there are others,
    # nothing once the target is alone (its own points, the robot's and the table's never count).
    assert [c["prior_obstacles"] > 0 for c in script.calls] == [c["objects"] > 1 for c in script.calls]
    placed = {p["index"]: p["category"] for p in line["placed"]}
    assert [a["category"] for a in line["attempts"]] == [placed[a["index"]] for a in line["attempts"]]


def test_round_ends_after_two_failures_in_a_row_a_success_resetting_the_count():
    line = small_round(Scripted(["fail", "ok", "fail", "fail", "ok"]))
    assert line["end"] == "failures"
    assert [a["success"] for a in line["attempts"]] == [False, True, False, False]
    assert len(line["removed"]) == 1
    assert line["attempts"][0]["reason"] == "slip"


def test_round_ends_when_no_seen_object_gives_a_plan():
    line = small_round(Scripted([None] * 20))
    assert line["end"] == "no_grasp"
    assert line["attempts"] == [] and line["removed"] == []
    # Every ranked object was tried once, in the rule's order, then the round gave up.
    assert 1 <= len(line["skipped"]) <= len(line["placed"])
    assert len({s["index"] for s in line["skipped"]}) == len(line["skipped"])
    # The log says why each object left was not attempted.
    why = {x["index"]: x["why"] for x in line["left"]}
    assert sorted(why) == [p["index"] for p in line["placed"]]
    assert all(why[s["index"]] == "no_plan" for s in line["skipped"])
    assert set(why.values()) <= {"no_plan", "few_pixels", "no_depth", "out_of_reach"}


def test_each_object_is_seen_from_the_overview_that_shows_it_most():
    import dataclasses

    from grasping.declutter import _draw_instances
    from grasping.scene import SceneConfig
    from sim.camera import Camera
    from sim.masks import MaskErrorConfig
    from sim.scene import place_objects, settle
    from sim.seeding import make_rng
    from sim.world import World, WorldConfig

    exact = dataclasses.replace(SMALL, mask_errors=MaskErrorConfig(enabled=False))  # masks need no draws
    rng = make_rng("test-overviews", 0)
    world = World(WorldConfig())
    try:
        placed = place_objects(world, _draw_instances(rng, exact), rng, exact.clutter)
        settle(world, [o.body for o in placed], exact.clutter)
        objects = dict(enumerate(placed))
        camera = Camera(SceneConfig().camera)
        poses = overview_poses(exact)
        assert len(poses) == 2 and not np.allclose(poses[0], poses[1])
        single = [look(world, camera, [T], objects, make_rng("v", 0), exact) for T in poses]
        both = look(world, camera, poses, objects, make_rng("v", 0), exact)
    finally:
        world.close()
    for k, s in enumerate(both):
        views = [v[k] for v in single]
        best = max(views, key=lambda v: v.visible_pixels)
        assert s.visible_pixels == best.visible_pixels
        assert np.allclose(s.centroid, best.centroid, atol=2e-3, equal_nan=True)  # depth noise differs by draw
        # The obstacle points are what both overviews show besides the object.
        assert abs(len(s.obstacles) - sum(len(v.obstacles) for v in views)) <= 0.02 * len(s.obstacles) + 5


def test_a_target_without_a_plan_is_skipped_for_the_next_one():
    line = small_round(Scripted([None, "ok", "ok", "ok", "ok"]))
    assert line["skipped"][0]["reason"] == "no_reachable_grasp"
    assert line["attempts"][0]["success"] and line["attempts"][0]["index"] != line["skipped"][0]["index"]


def test_a_round_is_fixed_by_seed_and_index():
    a, b = small_round(Scripted(["ok"] * 5)), small_round(Scripted(["ok"] * 5))
    strip = lambda line: {k: v for k, v in line.items() if k != "seconds"} | {
        "attempts": [{k: v for k, v in x.items() if k != "seconds"} for x in line["attempts"]]}
    assert strip(a) == strip(b)
    assert round_seed(3, 0) == a["seed"] != round_seed(3, 1) and round_seed(4, 0) != a["seed"]


# Summary and resume ---------------------------------------------------------------------------


def test_summary_counts_gsr_over_attempts_and_dr_over_placed_objects_with_wilson_intervals():
    def attempt(i, cat, ok, reason="success"):
        return {"index": i, "category": cat, "rest_pose": "side" if cat == "can" else "upright",
                "success": ok, "reason": reason}

    lines = [
        {"round": 0, "placed": [{"index": i, "category": c, "rest_pose": "upright"} for i, c in enumerate(["can", "box", "mug"])],
         "attempts": [attempt(0, "can", True), attempt(1, "box", False, "slip"), attempt(1, "box", True)],
         "removed": [0, 1], "skipped": [], "end": "no_grasp"},
        {"round": 1, "placed": [{"index": 0, "category": "can", "rest_pose": "side"}],
         "attempts": [attempt(0, "can", False, "empty_grasp"), attempt(0, "can", False, "slip")],
         "removed": [], "skipped": [], "end": "failures"},
    ]
    s = summarize_rounds(lines, "oracle")
    assert (s["rounds"], s["attempts"], s["successes"], s["placed"], s["removed"]) == (2, 5, 2, 4, 2)
    assert s["gsr"] == pytest.approx(40.0) and s["dr"] == pytest.approx(50.0)
    assert s["gsr_ci95"] == list(wilson_interval(2, 5)) and s["dr_ci95"] == list(wilson_interval(2, 4))
    assert s["failures"] == {"empty_grasp": 1, "slip": 2}
    assert s["ends"] == {"clear": 0, "failures": 1, "no_grasp": 1, "worker_died": 0}
    can = s["per_category"]["can"]
    assert (can["attempts"], can["successes"], can["placed"], can["removed"]) == (3, 1, 2, 1)
    mug = s["per_category"]["mug"]
    assert mug["attempts"] == 0 and mug["gsr"] is None and mug["dr"] == 0.0  # nothing tried: no rate


def test_declutter_appends_a_line_per_round_and_resumes_from_the_log(tmp_path):
    log = tmp_path / "declutter.jsonl"
    first = Scripted(["ok"] * 20)
    one = declutter(1, 3, "oracle", factory=oracle, config=SMALL, log_path=log, attempt_fn=first)
    assert len(log.read_text().splitlines()) == 1 and one["rounds"] == 1
    again = Scripted(["ok"] * 20)
    two = declutter(2, 3, "oracle", factory=oracle, config=SMALL, log_path=log, attempt_fn=again)
    lines = [json.loads(x) for x in log.read_text().splitlines()]
    assert [x["round"] for x in lines] == [0, 1] and two["rounds"] == 2
    assert len(again.calls) == len(lines[1]["attempts"])  # round 0 was read back, not run again
    assert {"gsr", "dr", "rounds", "attempts", "per_category"} <= set(two)
    with pytest.raises(ValueError, match="another benchmark configuration"):
        declutter(1, 4, "oracle", factory=oracle, config=SMALL, log_path=log, attempt_fn=again)


def test_bad_declutter_settings_are_one_line_errors():
    with pytest.raises(ValueError, match="rigid categories only"):
        DeclutterConfig(categories=("laptop",))
    with pytest.raises(ValueError, match="--objects must be at least 1"):
        DeclutterConfig(objects=0)
    with pytest.raises(ValueError, match="at least one overview camera"):
        DeclutterConfig(overview_azimuths_deg=())
    with pytest.raises(ValueError, match="--rounds must be at least 1"):
        declutter(0, 0)


@pytest.mark.slow
def test_an_oracle_round_removes_objects_and_keeps_its_books():
    line = run_round(0, 0, oracle, config=DeclutterConfig(objects=2, cache_dir=str(default_cache_dir())))
    n = len(line["placed"])
    assert line["end"] in ("clear", "failures", "no_grasp")
    assert len(line["removed"]) == sum(a["success"] for a in line["attempts"]) >= 1
    assert len(line["removed"]) + len(line["fell"]) <= n
    if line["end"] == "clear":
        assert len(line["removed"]) + len(line["fell"]) == n


class Dies:
    """An attempt whose process is killed (the OOM killer, kill -9) before it can answer."""

    def __call__(self, scene, estimator, seed, config, planner, observer, mask_errors):
        import os
        import signal

        os.kill(os.getpid(), signal.SIGKILL)


class Parity:
    """An attempt that plans and succeeds when its seed is even: an outcome fixed by the round."""

    def __call__(self, scene, estimator, seed, config, planner, observer, mask_errors):
        observer.on_plan(None)
        return EpisodeResult(seed % 2 == 0, Reason.SUCCESS if seed % 2 == 0 else Reason.SLIP, seed, detail="parity")


@pytest.mark.slow
def test_rounds_in_two_workers_match_one_process_and_a_dead_round_is_logged(tmp_path):
    one = declutter(3, 3, "oracle", factory=oracle, config=SMALL, attempt_fn=Parity(), log_path=tmp_path / "1.jsonl")
    two = declutter(3, 3, "oracle", factory=oracle, config=SMALL, attempt_fn=Parity(), log_path=tmp_path / "2.jsonl",
                    workers=2)

    def rounds(path):
        lines = sorted((json.loads(x) for x in path.read_text().splitlines()), key=lambda x: x["round"])
        for x in lines:
            x.pop("seconds")
            for a in x["attempts"]:
                a.pop("seconds")
        return lines

    assert rounds(tmp_path / "1.jsonl") == rounds(tmp_path / "2.jsonl")
    assert {k: v for k, v in one.items()} == {k: v for k, v in two.items()}
    assert one["attempts"] > 0 and 0 < one["successes"] < one["attempts"]
    dead = declutter(2, 3, "oracle", factory=oracle, config=SMALL, attempt_fn=Dies(), workers=2)
    assert dead["rounds"] == 2 and dead["ends"]["worker_died"] == 2 and dead["attempts"] == 0
