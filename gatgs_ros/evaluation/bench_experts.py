"""The bench's expert cache: each case with its ECBS solution, one ``experts.jsonl`` record.

A record carries the case itself (map rows, starts, goals) and the limits it
was solved within, so every method and every rerun reuses one solve, and a
cache from other limits or an older case generator is recognised as stale.
Imports no torch.
"""

from __future__ import annotations

import hashlib
import time
from typing import Optional, Tuple

from gatgs_ros.core import metrics
from gatgs_ros.core.astar import DistanceCache
from gatgs_ros.core.cases import Case
from gatgs_ros.core.ecbs import SearchLimits, solve_ecbs
from gatgs_ros.core.grid import GridMap
from gatgs_ros.core.movingai import BLOCKED_CHAR, map_rows
from gatgs_ros.core.reference import NOT_RUN, lower_bound

from .store import encode_paths


def fingerprint(case: Case) -> str:
    """Hash the map, starts and goals: what a cached expert solution belongs to."""
    shape, grid, starts, goals = case.key()
    digest = hashlib.sha256(repr((shape, starts, goals)).encode() + grid)
    return digest.hexdigest()[:16]


def case_from_record(record: dict) -> Case:
    """Rebuild the :class:`Case` stored in an ``experts.jsonl`` record."""
    grid = [[1 if ch == BLOCKED_CHAR else 0 for ch in row] for row in record["map"]]
    return Case(GridMap(grid), tuple(map(tuple, record["starts"])),
                tuple(map(tuple, record["goals"])), record["case"])


def cache_key(limits: Optional[SearchLimits]) -> dict:
    """Return the ECBS limits a cached solution is valid for (``None``: no expert asked)."""
    if limits is None:
        return {"solver": None}
    return {"w": float(limits.w), "node_limit": int(limits.node_limit),
            "time_limit_s": float(limits.time_limit_s)}


def solve_expert(task: Tuple[str, int, int, Case, SearchLimits]) -> dict:
    """Solve one case with ECBS; return its ``experts.jsonl`` record."""
    preset, seed, index, case, limits = task
    cpu = time.process_time()
    res = solve_ecbs(case.gmap, case.starts, case.goals, limits)
    record = {"preset": preset, "seed": seed, "index": index, "case": case.name,
              "fingerprint": fingerprint(case), "expert": cache_key(limits),
              "height": case.gmap.height, "width": case.gmap.width,
              "map": map_rows(case.gmap), "starts": [list(c) for c in case.starts],
              "goals": [list(c) for c in case.goals], "solved": bool(res.success),
              "reason": res.reason, "makespan": None, "flowtime": None,
              "lower_bound": res.lower_bound, "expanded": res.expanded,
              "soc_lower_bound": lower_bound(case, DistanceCache(case.gmap)),
              "wall_time": res.wall_time, "cpu_time": time.process_time() - cpu,
              "paths": None}
    if res.success:
        record.update(makespan=metrics.makespan(res.paths, case.goals),
                      flowtime=metrics.flowtime(res.paths, case.goals),
                      paths=encode_paths(res.paths, case.goals, case.gmap.width))
    return record


def unsolved_record(task: Tuple[str, int, int, Case, None]) -> dict:
    """Return the ``experts.jsonl`` record of a case the expert is not asked to solve."""
    preset, seed, index, case, limits = task
    return {"preset": preset, "seed": seed, "index": index, "case": case.name,
            "fingerprint": fingerprint(case), "expert": cache_key(limits),
            "height": case.gmap.height, "width": case.gmap.width,
            "map": map_rows(case.gmap), "starts": [list(c) for c in case.starts],
            "goals": [list(c) for c in case.goals], "solved": False, "reason": NOT_RUN,
            "makespan": None, "flowtime": None, "lower_bound": None, "expanded": 0,
            "soc_lower_bound": lower_bound(case, DistanceCache(case.gmap)),
            "wall_time": 0.0, "cpu_time": 0.0, "paths": None}


def expert_case_record(expert: dict, model_id: str, name: str) -> dict:
    """Build the expert's reference row of ``cases.jsonl`` for one solved case."""
    return {"preset": expert["preset"], "seed": expert["seed"], "index": expert["index"],
            "case": expert["case"], "method": name, "model": model_id,
            "time_limit_factor": None, "agents": len(expert["starts"]), "success": True,
            "steps": expert["makespan"], "time_limit": None,
            "makespan": expert["makespan"], "flowtime": expert["flowtime"],
            "expert_makespan": expert["makespan"], "expert_flowtime": expert["flowtime"],
            "flowtime_variation": 0.0, "soc_lower_bound": expert.get("soc_lower_bound"),
            "soc_ratio": metrics.cost_ratio(expert["flowtime"], expert["soc_lower_bound"])
            if expert.get("soc_lower_bound") is not None else None,
            "comm_frequency": None,
            "expert_guided_steps": None, "arrived": len(expert["starts"]),
            "wall_time": expert["wall_time"], "cpu_time": expert.get("cpu_time")}
