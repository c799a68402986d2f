"""The result of a grid_sim episode: outcome, settings, trajectories, counts and timings.

One function over the node's books, so the node module keeps to moving messages.
"""

from __future__ import annotations

import statistics

from gatgs_msgs.msg import RobotAction

from gatgs_ros.core import metrics
from gatgs_ros.core.movingai import map_rows


def episode_result(node, success: bool, message: str, startup_missing) -> dict:
    """Return the result JSON of ``node``'s episode (what ``result_file`` holds)."""
    book = node.book
    goals = book.goals
    paths = book.trajectories
    flow, makespan = metrics.flowtime(paths, goals), metrics.makespan(paths, goals)
    lifelong = {"lifelong": node.tracker is not None, "serve": node.serve}
    if node.navigation is not None:
        lifelong["navigate"] = node.navigation.summary()
    if node.tracker is not None:  # as the in-process simulate_lifelong counts them
        makespan, flow = node.tracker.costs()
        lifelong.update(node.tracker.summary(max(book.time_limit, 1)),
                        tasks_file=node.cfg["tasks_file"] or None,
                        task_seed=None if node.cfg["tasks_file"] else
                        int(node.cfg["task_seed"]))
    expert = node.expert
    fv = None
    if success and expert is not None and expert.flowtime is not None:
        fv = metrics.flowtime_variation(flow, expert.flowtime)
    walls = node.step_wall
    total = sum(walls)
    cross = book.cross_check()
    return {
        "case": node.case_name, "episode_id": node.episode_id,
        "case_digest": node.case_digest, "fleet_key": node.key is not None,
        "map_size": [node.case.gmap.height, node.case.gmap.width],
        # the case itself, so a result is rendered or replayed from its own data
        "map": map_rows(node.case.gmap), "starts": [list(c) for c in node.case.starts],
        "goals": [list(c) for c in node.case.goals],
        "num_agents": book.num_robots, "success": success, "message": message,
        # grid_sim's own settings; the preference rule is each agent's (in its log)
        "shield": {k: node.shielding.as_dict()[k] for k in ("shield", "vertex_tie", "swap")},
        "steps": book.step, "time_limit": book.time_limit,
        "time_limit_source": node.limit_source,
        "expert_makespan": None if expert is None else expert.makespan,
        "expert_flowtime": None if expert is None else expert.flowtime,
        "makespan": makespan, "flowtime": flow, **lifelong,
        "flowtime_variation": fv,
        "comm_frequency": sum(r.transfers for r in book.robots),
        "transfers_per_agent": [r.transfers for r in book.robots],
        "requests": {"sent": sum(r.requests_sent for r in book.robots),
                     "failed": sum(r.requests_failed for r in book.robots),
                     "timed_out": sum(r.requests_timed_out for r in book.robots)},
        "messages_by_kind": dict(book.messages),
        "cross_check": cross,
        "rejected": {"by_reason": dict(book.rejections),
                     "samples": list(book.rejection_samples)},
        "lost_robots": book.lost_robots(),
        "strangers": sorted(node._strangers.values(), key=lambda x: x["topic"]),
        "other_episodes": [v for _, v in sorted(node._others.items())],
        "rejected_by_robots": [r.reported_rejected for r in book.robots],
        "startup_missing": startup_missing or [],
        "shielded_moves": book.shielded_moves,
        "expert_steps_per_agent": [sum(1 for m in r.modes if m == RobotAction.MODE_EXPERT)
                                   for r in book.robots],
        "expert_guided_steps": [[t for t, m in zip(r.mode_steps, r.modes)
                                 if m == RobotAction.MODE_EXPERT] for r in book.robots],
        "trajectories": [[list(c) for c in p] for p in paths],
        "step_wall_s": walls,
        "wall": {"init_s": node._init_s, "connect_s": node._startup_s,
                 "episode_s": total,
                 "steps_per_s": (len(walls) / total) if total > 0 else None,
                 "step_median_s": statistics.median(walls) if walls else None,
                 "step_p95_s": metrics.percentile(walls, 0.95),
                 "sim_busy_median_s": statistics.median(node.sim_busy or [0.0]),
                 "decide_median_s": statistics.median(
                     [d for r in book.robots for d in r.decide_s] or [0.0])},
        "exit_code": node.exit_code,
    }
