"""Replay one episode and say what the free-motion search did in it.

    PYTHONPATH=. python scripts/free_motion_replay.py --category dishwasher --seed 461452543 --checkpoints runs/occl/dishwasher-stream

Prints every plan the episode runs (its candidate, phases and searched waypoints), every search
(found or not, its time; for one refused at once, the thinned points in the hand's grown boxes at
each end), and the first contact of the robot with the target during each planned free motion
(which robot link, which of the target's links, where). The
episode runs as a benchmark worker runs it (`EPISODE_THREADS`), so a benchmark's seed replays.
"""
from __future__ import annotations

import argparse
import time

import numpy as np
import torch

import grasping.episode as episode
import grasping.feasibility as feasibility
from grasping.episode import EPISODE_THREADS, EpisodeConfig, run_episode


def _traced_search(search):
    def traced(kin, q_start, q_goal, config, clutter, width):
        t = time.perf_counter()
        path = search(kin, q_start, q_goal, config, clutter, width)
        took = time.perf_counter() - t
        if path is not None:
            print(f"search: {len(path) - 2} waypoints in {took:.2f} s")
            return path
        ends = np.stack([q_start, q_goal])
        thinned = feasibility.search_obstacles(clutter, config)
        counts = feasibility.clutter_counts(kin, ends, width, thinned, config, True)
        print(f"search: none in {took:.2f} s (thinned points in the way at the start / goal: {counts[0]} / {counts[1]})")
        return None
    return traced


def _traced_execute(execute):
    def traced(self, plan):
        way = 0 if plan.q_way is None else len(plan.q_way)
        print(f"plan: {plan.candidate.label} {[p.name for p in plan.plan.phases]}, {way} searched waypoints")
        return execute(self, plan)
    return traced


def _traced_move(move):
    def traced(self, phase, plan):
        client, robot, body = self.scene.world.client, self.scene.robot.uid, self.scene.body_id
        step, touched = self.ctl.step, []

        def checked_step():
            step()
            contacts = [] if touched else client.getContactPoints(bodyA=robot, bodyB=body)
            if contacts:
                link = contacts[0][3]
                name = client.getJointInfo(robot, link)[12].decode() if link >= 0 else "base"
                touched.append((self.ctl.time, name, contacts[0][4], np.round(contacts[0][5], 3)))

        self.ctl.step = checked_step
        try:
            result = move(self, phase, plan)
        finally:
            self.ctl.step = step
        if touched:
            t, name, part, where = touched[0]
            print(f"  the robot touched the target at t = {t:.2f} s in the free motion {phase.name!r}: "
                  f"{name} on the target's link {part} at {where} (world)")
        return result
    return traced


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--category", required=True)
    parser.add_argument("--seed", type=int, required=True, help="the episode seed (a benchmark log's `seed`)")
    parser.add_argument("--checkpoints", default=None, help="checkpoint folder (default: the shipped ones)")
    parser.add_argument("--estimator", default="flow6d")
    args = parser.parse_args()
    torch.set_num_threads(EPISODE_THREADS)
    feasibility._search_round = _traced_search(feasibility._search_round)
    loop = episode._Episode  # the closed loop's internals: a diagnostic, not an API
    loop._execute = _traced_execute(loop._execute)
    loop._move = _traced_move(loop._move)
    # Every view from scratch, as the replayed failures were found.
    result = run_episode(args.category, args.seed, args.estimator, checkpoint_dir=args.checkpoints,
                         config=EpisodeConfig(tracking=False))
    print(f"{result.reason.value}: {result.detail}")


if __name__ == "__main__":
    main()
