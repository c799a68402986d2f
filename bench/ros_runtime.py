"""Benchmark of the ROS runtime against the in-process simulator on the same cases.

For each run of ``config/ros_bench.yaml`` (a preset, robots split ``K`` per agent
process, a model: the untrained net, the shipped one or a checkpoint) it starts
``grid_sim`` and the agents on a fresh ROS domain (loopback only), lets the
episode run, and reads the step wall times from the result JSON; then it rolls
the same case, model and limit out in-process through
:class:`gatgs_ros.policy.api.Planner`, timing each step.  It reports steps per
second and per-step latency (median, p95) of both and their ratio (the ROS run's
first step, which waits for the feature services to be discovered, is also shown
apart), the fleet's peak memory (sum over every process of RSS, and of PSS,
which counts shared pages once), the application messages per step (sense,
action, feature requests and replies, status, clock: what grid_sim counts, not
DDS's own discovery and acknowledgement traffic), the startup time, and whether
the trajectories agree.

``--hosts K`` (root) runs each episode through ``scripts/netns_fleet.sh``: grid_sim
and the agents on K network-namespace hosts joined by a bridge, over UDP.

    python bench/ros_runtime.py                       # every run of the config
    python bench/ros_runtime.py --preset 20x20_10 --per-process 1 10 --time-limit 40
    python bench/ros_runtime.py --preset 20x20_10 --per-process 5 --model shipped
    python bench/ros_runtime.py --preset 65x65_100 --per-process 25 --hosts 5

Output is Markdown, ready for the README.  Speed is measured here, not in tests.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from gatgs_ros.config import load_config, load_node_config  # noqa: E402
from gatgs_ros.core.arbiter import ARBITRATIONS  # noqa: E402
from gatgs_ros.core.metrics import percentile  # noqa: E402
from gatgs_ros.ros.domains import take_free_domain  # noqa: E402
from gatgs_ros.ros.launcher import FleetLauncher  # noqa: E402
from gatgs_ros.ros.node_runtime import EXECUTORS  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
UNTRAINED, SHIPPED = "untrained", "shipped"  # a run's model, besides a checkpoint path
BIN = Path(os.environ.get("GATGS_VENV", REPO / ".venv")) / "lib" / "gatgs_ros"


def _proc_kib(pid: int, path: str, field: str) -> int:
    try:
        with open(f"/proc/{pid}/{path}") as fh:
            for line in fh:
                if line.startswith(field):
                    return int(line.split()[1])
    except (FileNotFoundError, ProcessLookupError, PermissionError):
        pass
    return 0


class MemorySampler(threading.Thread):
    """Sum RSS and PSS over a set of processes every ``period`` s; keep the peaks.

    ``pids`` is a list, or a callable returning the current list (processes
    started by a script appear while it runs).
    """

    def __init__(self, pids, period: float):
        super().__init__(daemon=True)
        self.pids = pids if callable(pids) else (lambda: list(pids))
        self.period = period
        self.peak_rss = self.peak_pss = 0
        self._stop_event = threading.Event()

    def run(self):
        """Sample until stopped."""
        while not self._stop_event.is_set():
            pids = self.pids()
            rss = sum(_proc_kib(p, "status", "VmRSS:") for p in pids)
            pss = sum(_proc_kib(p, "smaps_rollup", "Pss:") for p in pids)
            self.peak_rss = max(self.peak_rss, rss)
            self.peak_pss = max(self.peak_pss, pss)
            self._stop_event.wait(self.period)

    def stop(self):
        """End the sampling."""
        self._stop_event.set()
        self.join()


def _stop(procs) -> None:
    for p in procs:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGTERM)
    for p in procs:
        try:
            p.wait(20)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()


def _fleet_on_loopback(n, case, sim_params, agent_params, per_process, env, cfg,
                       folder: Path):
    """Start grid_sim and the agent processes here; wait for the end."""
    with FleetLauncher(folder, case, sim_params, agent_params, bin_dir=BIN, env=env) as fleet:
        fleet.start_sim()
        for k in range(0, n, per_process):
            fleet.start_agents(range(k, min(n, k + per_process)))
        sampler = MemorySampler(fleet.pids(), float(cfg["memory_poll_s"]))
        sampler.start()
        code = fleet.wait_sim()
        sampler.stop()
        return code, len(fleet.pids()), sampler


def _run_pids(folder: Path):
    """Return the grid_sim and agent pids a run_episode.sh run has written so far."""
    pids = []
    for listing in [folder / "grid_sim.pid", *folder.glob("*/agent_pids")]:
        try:
            pids += [int(line.split()[0]) for line in listing.read_text().splitlines()
                     if line.strip()]
        except (FileNotFoundError, ValueError):
            pass
    return pids


def _fleet_over_hosts(hosts, case, sim_params, agent_params, per_process, env, cfg,
                      folder: Path):
    """Run the episode through netns_fleet.sh on ``hosts`` namespaces; wait for the end."""
    argv = ["bash", str(REPO / "scripts" / "netns_fleet.sh"), "--hosts", str(hosts),
            "--run-dir", str(folder), "--per-process", str(per_process)]
    for key, value in case.items():
        argv += [f"--{key.replace('_', '-')}", str(value)]
    for key, value in sim_params.items():
        if key not in case:
            argv += ["--sim-param", f"{key}:={value}"]
    for key, value in agent_params.items():
        if key in ("model", "variant"):
            argv += [f"--{key}", str(value)]
        elif key not in case:
            argv += ["--agent-param", f"{key}:={value}"]
    with open(folder / "netns_fleet.log", "w") as log:
        proc = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, env=env,
                                start_new_session=True)
    try:
        sampler = MemorySampler(lambda: _run_pids(folder), float(cfg["memory_poll_s"]))
        sampler.start()
        code = proc.wait()
        sampler.stop()
    finally:
        _stop([proc])
    return code, len(_run_pids(folder)), sampler


def ros_episode(preset, seed, case_index, variant, model, per_process, time_limit, cfg,
                folder: Path, hosts: int = 0, executor: str = "", arbitration: str = ""):
    """Run one episode through grid_sim and agent processes; return its numbers.

    ``executor`` (both nodes' parameter) and ``arbitration`` (grid_sim's) are left at
    the nodes' defaults when empty.
    """
    from gatgs_ros.presets import get_preset

    n = get_preset(preset).num_agents
    case = {"preset": preset, "seed": seed, "case_index": case_index}
    result_file = folder / "result.json"
    domain, domain_lock = take_free_domain()  # a fresh one per episode, freed after
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain),
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    sim_params = {**case, "result_file": result_file, "time_limit": time_limit,
                  "step_deadline_s": cfg["step_deadline_s"],
                  "startup_timeout_s": cfg["startup_timeout_s"]}
    agent_params = {**case, "variant": variant, "feature_timeout_s": cfg["feature_timeout_s"]}
    if executor:
        sim_params["executor"] = agent_params["executor"] = executor
    if arbitration:
        sim_params["arbitration"] = arbitration
    if model != UNTRAINED:
        agent_params["model"] = model
    else:
        agent_params.update(model=UNTRAINED, untrained_seed=cfg["untrained_seed"],
                            untrained_gain=cfg["untrained_gain"])
    began = time.perf_counter()
    with domain_lock:
        if hosts:
            code, processes, sampler = _fleet_over_hosts(hosts, case, sim_params,
                                                         agent_params, per_process, env,
                                                         cfg, folder)
        else:
            code, processes, sampler = _fleet_on_loopback(n, case, sim_params, agent_params,
                                                          per_process, env, cfg, folder)
    wall = time.perf_counter() - began
    result = json.loads(result_file.read_text())
    steps = result["step_wall_s"]
    messages = sum(result["messages_by_kind"].values())
    negotiation = result.get("negotiation", {}).get("messages", 0)
    return {"code": code, "processes": processes, "steps": len(steps),
            "messages_per_step": (messages + negotiation) / max(1, len(steps)),
            "negotiation_per_step": negotiation / max(1, len(steps)),
            "steps_per_s": len(steps) / sum(steps), "first_step_ms": 1e3 * steps[0],
            "later_steps_per_s": (len(steps) - 1) / sum(steps[1:]) if len(steps) > 1 else None,
            "median_ms": 1e3 * statistics.median(steps),
            "p95_ms": 1e3 * percentile(steps, 0.95),
            "startup_s": result["wall"]["init_s"] + result["wall"]["connect_s"],
            "wall_s": wall, "peak_rss_gib": sampler.peak_rss / 2 ** 20,
            "peak_pss_gib": sampler.peak_pss / 2 ** 20, "result": result}


def _echo(domain: str, stop, burst: int, kind: str) -> None:
    """Answer every ``/floor/sense_<i>`` with a ``/floor/action_<i>`` of its step (a child)."""
    os.environ["ROS_DOMAIN_ID"] = domain
    import rclpy  # noqa: PLC0415 (the bench itself needs rclpy only for the floor)
    from gatgs_msgs.msg import RobotAction, RobotSense  # noqa: PLC0415
    from rclpy.task import Future  # noqa: PLC0415

    from gatgs_ros.ros import protocol  # noqa: PLC0415
    from gatgs_ros.ros.node_runtime import make_executor  # noqa: PLC0415

    rclpy.init()
    node = rclpy.create_node("floor_echo")
    qos = protocol.step_qos(10)
    for i in range(burst):
        pub = node.create_publisher(RobotAction, f"/floor/action_{i}", qos)
        node.create_subscription(RobotSense, f"/floor/sense_{i}",
                                 lambda msg, pub=pub: pub.publish(RobotAction(step=msg.step)),
                                 qos)
    executor = make_executor(kind)
    executor.add_node(node)
    never = Future()
    while not stop.is_set():
        executor.spin_until_future_complete(never, timeout_sec=0.05)
    node.destroy_node()
    rclpy.try_shutdown()


def _cpu_s(pid: int) -> float:
    """CPU seconds (user + system, every thread) process ``pid`` has used so far."""
    with open(f"/proc/{pid}/stat") as fh:
        fields = fh.read().rpartition(")")[2].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def loopback_floor(rounds: int, domain: str, burst: int = 1, kind: str = "events") -> dict:
    """Time ``rounds`` lock-step rounds with another process over loopback DDS (ms).

    A round is ``burst`` RobotSense messages out (one topic each, as grid_sim's to
    ``burst`` robots) and the ``burst`` RobotAction answers back, nothing computed,
    on executor ``kind`` on both sides: the least a lock-step step of ``burst``
    robots costs.  The senses carry a 7 x 7 window, as the robots' do.  Also the
    CPU both processes spend per round (every thread, DDS's included).
    """
    import multiprocessing  # noqa: PLC0415

    import rclpy  # noqa: PLC0415
    from gatgs_msgs.msg import RobotAction, RobotSense  # noqa: PLC0415
    from rclpy.task import Future  # noqa: PLC0415

    from gatgs_ros.ros import protocol  # noqa: PLC0415
    from gatgs_ros.ros.node_runtime import make_executor  # noqa: PLC0415

    saved = os.environ.get("ROS_DOMAIN_ID")
    os.environ["ROS_DOMAIN_ID"] = domain
    context = multiprocessing.get_context("spawn")
    stop = context.Event()
    child = context.Process(target=_echo, args=(domain, stop, burst, kind), daemon=True)
    child.start()
    rclpy.init()
    try:
        node = rclpy.create_node("floor_probe")
        qos = protocol.step_qos(10)
        pubs = [node.create_publisher(RobotSense, f"/floor/sense_{i}", qos)
                for i in range(burst)]
        round_ = {"step": -1, "answers": 0, "done": Future()}

        def answered(msg):
            if msg.step == round_["step"]:
                round_["answers"] += 1
                if round_["answers"] == burst:
                    round_["done"].set_result(True)

        for i in range(burst):
            node.create_subscription(RobotAction, f"/floor/action_{i}", answered, qos)
        executor = make_executor(kind)
        executor.add_node(node)

        def discovered():
            return all(p.get_subscription_count() and node.count_publishers(
                f"/floor/action_{i}") for i, p in enumerate(pubs))

        give_up, never = time.monotonic() + 60, Future()
        while not discovered() and time.monotonic() < give_up:
            executor.spin_until_future_complete(never, timeout_sec=0.05)
        if not discovered():
            raise RuntimeError("the floor's echo process was not discovered in 60 s")
        window = bytes(49)
        trips = []
        for k in range(rounds + 20):  # the first 20 warm up
            if k == 20:
                cpu = (time.process_time(), _cpu_s(child.pid))
            round_.update(step=k, answers=0, done=Future())
            began = time.perf_counter()
            for i, pub in enumerate(pubs):
                pub.publish(RobotSense(step=k, robot_id=i, fov_height=7, fov_width=7,
                                       fov_obstacles=window))
            executor.spin_until_future_complete(round_["done"], timeout_sec=5.0)
            if k >= 20:
                trips.append(time.perf_counter() - began)
        cpu_ms = [1e3 * (time.process_time() - cpu[0]) / rounds,
                  1e3 * (_cpu_s(child.pid) - cpu[1]) / rounds]
        node.destroy_node()
    finally:
        rclpy.try_shutdown()
        stop.set()
        child.join(10)
        if saved is None:
            os.environ.pop("ROS_DOMAIN_ID", None)
        else:
            os.environ["ROS_DOMAIN_ID"] = saved
    return {"rounds": rounds, "burst": burst, "executor": kind,
            "median_ms": 1e3 * statistics.median(trips),
            "p95_ms": 1e3 * percentile(trips, 0.95),
            "cpu_ms": {"probe": cpu_ms[0], "echo": cpu_ms[1]}}


def in_process_episode(preset, seed, case_index, variant, model, time_limit, cfg):
    """Roll the same case out in-process, timing each ``Planner.step``.

    Timed ``in_process_repeats`` times, each with a fresh policy and ``Planner`` (the
    same work: its embedding caches start empty, as the fleet's do); the BFS
    distance fields are shared between the repeats, as the fleet makes its own
    before step 0, outside the timed steps.  The repeat of median steps/s is reported.
    """
    from gatgs_ros.core.astar import DistanceCache
    from gatgs_ros.presets import generate_cases
    from gatgs_ros.core.shielding import apply_actions
    from gatgs_ros.policy.api import Planner, Policy
    from gatgs_ros.settings import sim_settings

    case = generate_cases(preset, case_index + 1, seed)[case_index]
    shielding = sim_settings().shielding
    distances = DistanceCache(case.gmap)
    repeats = []
    for _ in range(max(1, int(cfg["in_process_repeats"]))):
        policy = Policy.load(model, variant) if model != UNTRAINED else Policy.untrained(
            variant, int(cfg["untrained_seed"]), float(cfg["untrained_gain"]))
        planner = Planner(policy, case.gmap, case.goals, shielding, distances)
        positions = list(case.starts)
        paths = [[p] for p in positions]
        walls = []
        while len(walls) < time_limit and positions != list(case.goals):
            began = time.perf_counter()
            step = planner.step(positions)
            positions = apply_actions(positions, step.actions)
            walls.append(time.perf_counter() - began)
            for path, cell in zip(paths, positions):
                path.append(cell)
        repeats.append({"steps": len(walls), "steps_per_s": len(walls) / sum(walls),
                        "median_ms": 1e3 * statistics.median(walls),
                        "p95_ms": 1e3 * percentile(walls, 0.95), "paths": paths})
    repeats.sort(key=lambda r: r["steps_per_s"])
    return {**repeats[len(repeats) // 2], "repeats": len(repeats),
            "steps_per_s_range": [repeats[0]["steps_per_s"], repeats[-1]["steps_per_s"]]}


def model_of_run(model: str, variant: str) -> str:
    """Return what a run's ``model`` names: ``untrained``, or a checkpoint path.

    ``shipped`` is the variant's shipped checkpoint; a missing file is one line and
    exit 2.
    """
    from gatgs_ros.policy.checkpoint import ModelNotFound, resolve_model_file

    if model == UNTRAINED:
        return model
    try:
        return str(resolve_model_file(variant, None if model == SHIPPED else model))
    except ModelNotFound as err:
        print(f"ros_runtime.py: {err}", file=sys.stderr)
        raise SystemExit(2) from None


def main(argv=None) -> int:
    """Run the benchmark and print a Markdown table."""
    cfg = load_config("ros_bench")
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--preset", help="one preset instead of the config's runs")
    parser.add_argument("--per-process", type=int, nargs="+",
                        help="robots per agent process (with --preset)")
    parser.add_argument("--time-limit", type=int, default=cfg["time_limit"],
                        help="steps per episode; 0 = the episode's own limit")
    parser.add_argument("--model", default="",
                        help="every run's model: untrained, shipped or a checkpoint (default: "
                        "each run's own; with --preset untrained)")
    parser.add_argument("--variant", default=cfg["variant"])
    parser.add_argument("--seed", type=int, default=cfg["seed"])
    parser.add_argument("--case-index", type=int, default=cfg["case_index"])
    parser.add_argument("--json", help="also write every number to this file")
    parser.add_argument("--keep-logs", help="keep every run's logs and result under this folder")
    parser.add_argument("--executor", choices=EXECUTORS, default="",
                        help="the nodes' rclpy executor (default: config/agent.yaml's and "
                        "config/grid_sim.yaml's)")
    parser.add_argument("--arbitration", choices=ARBITRATIONS, default="",
                        help="grid_sim's arbitration (default: config/grid_sim.yaml's)")
    parser.add_argument("--hosts", type=int, default=0,
                        help="run over K network-namespace hosts (root; 0 = loopback)")
    args = parser.parse_args(argv)
    from gatgs_ros.policy.checkpoint import checkpoint_label

    runs = [dict(run) for run in cfg["runs"]]
    if args.preset:
        runs = [{"preset": args.preset, "per_process": args.per_process or [1],
                 "model": UNTRAINED}]
    for run in runs:
        run["model"] = model_of_run(args.model or run["model"], args.variant)
    rows = []
    print(f"ROS runtime vs in-process, {os.cpu_count()} CPUs, variant {args.variant} "
          f"(untrained: seed {cfg['untrained_seed']}, gain {cfg['untrained_gain']}), "
          f"executor {args.executor or 'the nodes default'}, "
          f"{args.arbitration or load_node_config('grid_sim')['arbitration']} arbitration; "
          f"in-process (central): the median of "
          f"{cfg['in_process_repeats']} roll-outs\n")
    kind = args.executor or load_node_config("agent")["executor"]
    domain, domain_lock = take_free_domain()
    with domain_lock:
        floors = [loopback_floor(int(cfg["floor_rounds"]), str(domain), burst, kind)
                  for burst in (1, int(cfg["floor_burst"]))]
    for f in floors:
        print(f"Floor ({kind} executor): {f['burst']} sense(s) out and {f['burst']} "
              f"action(s) back, to another process over loopback: {f['median_ms']:.2f} ms "
              f"(median of {f['rounds']} rounds; p95 {f['p95_ms']:.2f} ms); CPU per round "
              f"{f['cpu_ms']['probe']:.2f} ms here + {f['cpu_ms']['echo']:.2f} ms there")
    print()
    print("| preset | model | hosts | robots/process | processes | steps "
          "| ROS steps/s (after step 0) | ROS median / p95 ms | ROS step 0 ms "
          "| in-process steps/s | in-process median / p95 ms | ROS/in-process speed "
          "| fleet peak RSS / PSS GiB | messages/step (negotiation included) | startup s "
          "| same paths |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    where = f"{args.hosts} (netns)" if args.hosts else "loopback"
    for run in runs:
        preset = run["preset"]
        limit = args.time_limit
        if limit <= 0:
            from gatgs_ros.core.astar import DistanceCache
            from gatgs_ros.presets import generate_cases
            from gatgs_ros.core.reference import episode_time_limit, expert_reference
            from gatgs_ros.settings import sim_settings

            sim = sim_settings()
            case = generate_cases(preset, args.case_index + 1, args.seed)[args.case_index]
            distances = DistanceCache(case.gmap)
            limit = episode_time_limit(case, expert_reference(case, sim.expert, distances),
                                       distances, sim.time_limit)[0]
        model = run["model"]
        label = UNTRAINED if model == UNTRAINED else f"{Path(model).name} " \
            f"({checkpoint_label(model)})"
        local = in_process_episode(preset, args.seed, args.case_index, args.variant,
                                   model, limit, cfg)
        for k in run["per_process"]:
            if args.keep_logs:
                folder = Path(args.keep_logs) / f"{preset}_{Path(model).stem}_{k}"
                folder.mkdir(parents=True, exist_ok=True)
                ros = ros_episode(preset, args.seed, args.case_index, args.variant,
                                  model, int(k), limit, cfg, folder, args.hosts,
                                  args.executor, args.arbitration)
            else:
                with tempfile.TemporaryDirectory(prefix="gatgs_bench_") as tmp:
                    ros = ros_episode(preset, args.seed, args.case_index, args.variant,
                                      model, int(k), limit, cfg, Path(tmp), args.hosts,
                                      args.executor, args.arbitration)
            same = [[tuple(c) for c in p] for p in ros["result"]["paths"]] == \
                [[tuple(c) for c in p] for p in local["paths"]]
            row = {"preset": preset, "model": label, "hosts": args.hosts,
                   "per_process": int(k),
                   **{key: v for key, v in ros.items() if key != "result"},
                   "in_process": {key: v for key, v in local.items() if key != "paths"},
                   "ratio": ros["steps_per_s"] / local["steps_per_s"], "same_paths": same}
            rows.append(row)
            later = ros["later_steps_per_s"]
            print(f"| {preset} | {label} | {where} | {k} | {ros['processes'] - 1} "
                  f"| {ros['steps']} "
                  f"| {ros['steps_per_s']:.1f} ({later or 0:.1f}) "
                  f"| {ros['median_ms']:.1f} / {ros['p95_ms']:.1f} | {ros['first_step_ms']:.0f} "
                  f"| {local['steps_per_s']:.1f} | {local['median_ms']:.1f} / "
                  f"{local['p95_ms']:.1f} | {row['ratio']:.2f} "
                  f"| {ros['peak_rss_gib']:.2f} / {ros['peak_pss_gib']:.2f} "
                  f"| {ros['messages_per_step']:.0f} "
                  f"| {ros['startup_s']:.1f} | {'yes' if same else 'NO'} |", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps({"floors": floors, "runs": rows}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
