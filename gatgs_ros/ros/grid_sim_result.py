"""The result of a grid_sim episode: outcome, settings, trajectories, counts and timings.

One function over the node's books, so the node module keeps to moving messages.
The outcome is the in-process simulator's type (:class:`EpisodeResult`); the
books only a runtime keeps (requests, lost robots, the cross-check, wall
times) are its ``runtime`` part.
"""

from __future__ import annotations

import statistics

from gatgs_msgs.msg import RobotAction

from gatgs_ros.core import metrics
from gatgs_ros.core.episode_result import EpisodeResult
from gatgs_ros.core.movingai import map_rows


def episode_result(node, success: bool, message: str, startup_missing) -> EpisodeResult:
    """Return the result of ``node``'s episode (``result_file`` holds its JSON)."""
    book = node.book
    goals = book.goals
    paths = book.trajectories
    flow, makespan = metrics.flowtime(paths, goals), metrics.makespan(paths, goals)
    flags = {"lifelong": node.tracker is not None, "serve": node.serve}
    if node.navigation is not None:
        flags["navigate"] = node.navigation.summary()
    lifelong = {}
    if node.tracker is not None:  # as the in-process simulate_lifelong counts them
        makespan, flow = node.tracker.costs()
        lifelong = node.tracker.summary(max(book.time_limit, 1))
        flags.update(tasks_file=node.cfg["tasks_file"] or None,
                     task_seed=None if node.cfg["tasks_file"] else int(node.cfg["task_seed"]))
    expert = node.expert
    fv = None
    if success and expert is not None and expert.flowtime is not None:
        fv = metrics.flowtime_variation(flow, expert.flowtime)
    walls = node.step_wall
    total = sum(walls)
    cross = book.cross_check()
    return EpisodeResult(
        case=node.case_name, variant=None, shield=node.shielding.shield, success=success,
        paths=paths, comm_frequency=sum(r.transfers for r in book.robots),
        transfers_per_agent=[r.transfers for r in book.robots], makespan=makespan,
        flowtime=flow, steps=book.step, time_limit=book.time_limit,
        time_limit_source=node.limit_source,
        expert_makespan=None if expert is None else expert.makespan,
        expert_flowtime=None if expert is None else expert.flowtime,
        flowtime_variation=fv, wall_time=total, map=map_rows(node.case.gmap),
        starts=list(node.case.starts), goals=list(node.case.goals), message=message,
        **lifelong, runtime={
            "episode_id": node.episode_id, "case_digest": node.case_digest,
            "fleet_key": node.key is not None, **flags,
            # grid_sim's own shield settings; the preference rule is each agent's (its log)
            "shield_settings": dict({k: node.shielding.as_dict()[k]
                                     for k in ("shield", "vertex_tie", "swap", "hindrance")},
                                    arbitration=node.arbitration),
            **({} if node.negotiated is None else {"negotiation": node.negotiated.summary()}),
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
            "step_wall_s": walls,
            "wall": {"init_s": node._init_s, "connect_s": node._startup_s,
                     "episode_s": total,
                     "steps_per_s": (len(walls) / total) if total > 0 else None,
                     "step_median_s": statistics.median(walls) if walls else None,
                     "step_p95_s": metrics.percentile(walls, 0.95),
                     "sim_busy_median_s": statistics.median(node.sim_busy or [0.0]),
                     "decide_median_s": statistics.median(
                         [d for r in book.robots for d in r.decide_s] or [0.0])},
            "exit_code": node.exit_code})
