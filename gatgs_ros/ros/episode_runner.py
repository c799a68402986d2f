"""The engine of ``scripts/run_episode.sh``: start a fleet, wait for its end, summarise it.

The script checks its options, takes a free domain id (the lock's descriptor
comes along through ``exec``, so the id stays held until this process ends) and
builds the nodes' parameters; this module starts grid_sim and the agents with
the project's one launcher (:class:`~gatgs_ros.ros.launcher.FleetLauncher`),
the robots split into contiguous blocks, one per agent network namespace, and
``--per-process`` robots to a process.  It ends as soon as the outcome is
known: grid_sim's exit, an agent that refuses its parameters (exit 2, its
``[FATAL]`` line), or the ``--timeout``; every process it started is stopped on
the way out, on Ctrl-C and on SIGTERM.  In serve mode Ctrl-C ends serving:
grid_sim writes its result and the summary follows.

Exit codes are grid_sim's: 0 success, 1 failed episode, 2 bad input; 130 after
Ctrl-C, 143 after SIGTERM.
"""

from __future__ import annotations

import argparse
import re
import shutil
import signal
import sys
import time
from pathlib import Path
from typing import List, Optional, Sequence

from gatgs_ros.core.episode_result import EpisodeResult

from .launcher import FleetLauncher, Proc

PROG = "run_episode.sh"
_FATAL_PREFIX = re.compile(r"^\[FATAL\] (\[[0-9.]+\] \[[^]]*\]: )?")


class _Stop(Exception):
    """A signal that ends the run with ``code``."""

    def __init__(self, code: int):
        super().__init__(code)
        self.code = code


def _say(message: str) -> None:
    print(f"{PROG}: {message}", file=sys.stderr, flush=True)


def first_fatal(logs: Sequence[Path]) -> str:
    """Return the first ``[FATAL]`` line of ``logs`` without the logger's prefix ("": none)."""
    for log in logs:
        try:
            lines = log.read_text(errors="replace").splitlines()
        except OSError:
            continue
        for line in lines:
            if "FATAL" in line:
                return _FATAL_PREFIX.sub("", line.strip())
    return ""


def blocks(robots: int, hosts: int) -> List[range]:
    """Return ``hosts`` contiguous blocks of the robot ids ``0..robots-1`` (some may be empty)."""
    return [range(h * robots // hosts, (h + 1) * robots // hosts) for h in range(hosts)]


def _parse(argv) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n")[0])
    parser.add_argument("--robots", type=int, required=True)
    parser.add_argument("--per-process", type=int, required=True)
    parser.add_argument("--run-dir", type=Path, required=True)
    parser.add_argument("--result", type=Path, required=True)
    parser.add_argument("--timeout", type=int, default=0, help="seconds (0: none)")
    parser.add_argument("--json", action="store_true", help="print the whole result")
    parser.add_argument("--serve", action="store_true")
    parser.add_argument("--sim-netns", default="")
    parser.add_argument("--agent-netns", default="", help="NS[,NS...]")
    parser.add_argument("--sim-arg", action="append", default=[],
                        help="one --ros-args word for grid_sim (repeat)")
    parser.add_argument("--agent-arg", action="append", default=[],
                        help="one --ros-args word for every agent (repeat)")
    return parser.parse_args(argv)


def _netns(ns: str) -> List[str]:
    return ["ip", "netns", "exec", ns] if ns else []


def _start(fleet: FleetLauncher, args) -> List[Proc]:
    """Start grid_sim and the agents; write the pid files; return the agent processes."""
    fleet.start_sim(prefix=_netns(args.sim_netns))
    (args.run_dir / "grid_sim.pid").write_text(f"{fleet.sim.popen.pid}\n")
    hosts = args.agent_netns.split(",") if args.agent_netns else [""]
    procs = []
    for ns, block in zip(hosts, blocks(args.robots, len(hosts))):
        if not block:
            continue
        folder = args.run_dir / ns if ns else args.run_dir
        folder.mkdir(parents=True, exist_ok=True)
        if ns:
            _say(f"robots {block[0]}-{block[-1]} in {ns}")
        listing = []
        for k in range(block.start, block.stop, args.per_process):
            ids = list(range(k, min(block.stop, k + args.per_process)))
            proc = fleet.start_agents(ids, tag=f"agents_{ids[0]}", prefix=_netns(ns),
                                      log_dir=folder)
            listing.append(f"{proc.popen.pid} {','.join(map(str, ids))}\n")
            procs.append(proc)
        (folder / "agent_pids").write_text("".join(listing))
    return procs


def _wait(fleet: FleetLauncher, agents: List[Proc], timeout: int):
    """Wait for the outcome: ``(code, why)`` (``why`` empty when grid_sim ended it)."""
    began = time.monotonic()
    running = list(agents)
    while fleet.sim.popen.poll() is None:
        for proc in list(running):
            code = proc.popen.poll()
            if code is None:
                continue
            running.remove(proc)
            if code == 2:
                fatal = first_fatal([p.log for p in agents])
                return 2, ("an agent refused its parameters: "
                           + (fatal or f"exit code 2, no [FATAL] line (see {fleet.folder})"))
        if timeout > 0 and time.monotonic() - began >= timeout:
            return 1, f"no result after {timeout} s: giving up"
        time.sleep(0.2)
    code = fleet.sim.popen.wait()
    if code == 2:
        fatal = first_fatal([fleet.sim.log])
        return 2, "grid_sim stopped: " + (
            fatal or f"exit code 2, no [FATAL] line (see {fleet.sim.log})")
    return code, ""


def summary(r: EpisodeResult, path: Path) -> str:
    """Return the few lines that tell a person how an episode went."""
    books = r.runtime
    if books.get("serve"):
        outcome = "SERVED"
    elif books.get("lifelong"):
        outcome = "ALL TASKS DONE" if r.success else "HORIZON RUN"
    else:
        outcome = "SUCCESS" if r.success else "FAILED"
    lines = [f"{r.case}: {outcome} ({r.message}), shield {r.shield}",
             f"  robots {len(r.paths)}, steps {r.steps} of {r.time_limit}"
             f" ({r.time_limit_source}), makespan {r.makespan}, flowtime {r.flowtime}"
             f" (expert {r.expert_flowtime}), flowtime variation {r.flowtime_variation}"]
    if books.get("serve"):
        n = books["navigate"]
        lines.append(f"  served: {n['accepted']} goals accepted, {n['reached']} reached,"
                     f" {n['refused']} refused, {n['cancelled']} cancelled,"
                     f" {n['replaced']} replaced")
    if r.reached is not None:
        lines.append(f"  lifelong: {sum(len(g) for g in r.reached)} goals reached,"
                     f" throughput {r.throughput:.3f} goals a step")
    req, check = books["requests"], books["cross_check"]
    lines.append(f"  communication frequency {r.comm_frequency} feature transfers;"
                 f" requests sent {req['sent']}, failed {req['failed']}"
                 f" (timed out {req['timed_out']});"
                 f" cross-check {'consistent' if check['consistent'] else 'MISMATCH'}")
    lines.append(f"  messages {books['messages_by_kind']}")
    if "negotiation" in books:
        neg = books["negotiation"]
        lines.append(f"  negotiated arbitration: {neg['messages']} messages"
                     f" {neg['messages_by_kind']}, moves refused {neg['refused_moves']}")
    rejected = {k: v for k, v in books["rejected"]["by_reason"].items() if v}
    lost = [x["robot"] for x in books["lost_robots"]]
    lines.append(f"  rejected {rejected or 'none'}; lost robots {lost or 'none'}")
    w = books["wall"]
    if w["steps_per_s"]:
        lines.append(f"  {w['steps_per_s']:.1f} steps/s, step median"
                     f" {1e3 * w['step_median_s']:.1f} ms, p95 {1e3 * w['step_p95_s']:.1f} ms;"
                     f" grid_sim setup {w['init_s']:.1f} s, robots connected"
                     f" {w['connect_s']:.1f} s later")
    lines.append(f"  result: {path}")
    return "\n".join(lines)


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run one episode as ``run_episode.sh`` asked; return its exit code."""
    args = _parse(argv)
    grid_sim = shutil.which("grid_sim")  # as the shell finds it (PATH)
    if grid_sim is None:
        _say("grid_sim not found: run make setup")
        return 2
    fleet = FleetLauncher(args.run_dir, {}, bin_dir=Path(grid_sim).parent,
                          sim_args=args.sim_arg, agent_args=args.agent_arg,
                          result_file=args.result, remember=False)
    interrupted = []

    def on_int(*_):
        if args.serve and fleet.sim is not None and not interrupted:
            interrupted.append(True)  # ends serving: grid_sim writes its result
            _say("stopping the fleet")
            fleet.sim.kill(signal.SIGTERM)
            return
        _say("interrupted")
        raise _Stop(130)

    def on_term(*_):
        raise _Stop(143)

    signal.signal(signal.SIGINT, on_int)
    signal.signal(signal.SIGTERM, on_term)
    try:
        agents = _start(fleet, args)
        code, why = _wait(fleet, agents, args.timeout)
        if args.result.is_file():
            text = args.result.read_text()
            if args.json:
                sys.stdout.write(text)
            else:
                print(summary(EpisodeResult.from_json(text), args.result))
            sys.stdout.flush()
        elif not why:
            why = f"no result (grid_sim exit {code}); see {fleet.sim.log}"
        if why:
            _say(why)
        return code
    except _Stop as stop:
        return stop.code
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # nothing stops the cleanup
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        fleet.close()


if __name__ == "__main__":
    sys.exit(main())
