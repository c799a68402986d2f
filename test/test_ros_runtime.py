"""The distributed runtime end to end: real grid_sim and agent processes over real DDS.

Isolated domain and loopback discovery come from conftest; every process is started
in its own session and killed in ``finally``/``with``.  Runs use ``config/sim.yaml``'s
shield unless a test names one: CS-PIBT (``pibt``, sampled preferences) for GAT-GS
and GAT-G explicitly, the paper's ``idle`` shield in one run of its own.  Deadlines and request
timeouts are generous and only guard against hangs: nothing asserts on timing.
"""

import json
import os
import signal
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.ros
rclpy = pytest.importorskip("rclpy")
sys.path.insert(0, str(Path(__file__).resolve().parent))

from ros_support import (  # noqa: E402
    BIN, CALM_AGENT, CALM_STEP_DEADLINE_S, HANG_GUARD_S, REPO, Fleet, alive,
    assert_same_as_in_process, in_process, in_process_lifelong, kill_leftovers,
    model_for_tests, pids_of_run, without_torch, write_case,
)

TIME_LIMIT = 40
CALM_SIM = {"time_limit": TIME_LIMIT, "step_deadline_s": CALM_STEP_DEADLINE_S}


@pytest.fixture(scope="module")
def cases(tmp_path_factory):
    """Small dense cases (robots see each other often) and one preset case."""
    from gatgs_ros.presets import generate_cases

    out, folder = {}, tmp_path_factory.mktemp("cases")
    for name, h, w, n, seed in (("small", 10, 10, 5, 3), ("mid", 14, 14, 7, 11)):
        map_path, scen_path, case = write_case(folder, h, w, n, seed, name)
        out[name] = ({"map": map_path, "scen": scen_path}, case)
    out["preset"] = ({"preset": "20x20_10", "seed": 0, "case_index": 2},
                     generate_cases("20x20_10", 3, 0)[2])
    return out


def _run_fleet(folder, case_args, n, variant, model, per_process=None, sim=None,
               agent=None, agent_env=None):
    with Fleet(folder, case_args, {**CALM_SIM, **(sim or {})},
               {"variant": variant, "model": model, **CALM_AGENT, **(agent or {})},
               agent_env) as fleet:
        fleet.start_sim()
        ids = list(range(n))
        step = per_process or n
        for k in range(0, n, step):
            fleet.start_agents(ids[k:k + step])
        code = fleet.wait_sim()
        assert fleet.result_file.is_file(), fleet.logs()
        return code, fleet.result(), fleet


@pytest.mark.timeout(400)
@pytest.mark.parametrize("variant, transport", [("gat_gs", "service"), ("gat_g", "service"),
                                                ("gat_gs", "topic")])
def test_ros_run_equals_in_process(variant, transport, cases, model, tmp_path):
    """Check trajectories and per-agent transfers equal the in-process simulator's.

    Under CS-PIBT with sampled preferences, named on both sides: each robot draws
    its own order from (seed, robot id, step), grid_sim runs PIBT over them.  With
    ``embedding_transport:=topic`` the embeddings travel on the robots' topics
    instead of in the replies: the robots run three to a process (values cross
    processes on the topics) and sign everything with a fleet key, so a sample is
    only used if its signature holds.
    """
    agent, sim, per_process = {"preferences": "sampled"}, {"shield": "pibt"}, None
    if transport == "topic":
        key = tmp_path / "fleet.key"
        key.write_text("k" * 32)
        agent.update(embedding_transport="topic", fleet_key_file=key)
        sim["fleet_key_file"] = key
        per_process = 3
    total_comm = 0
    for name, (case_args, case) in cases.items():
        if transport == "topic" and name == "mid":
            continue  # the small dense case and the preset's suffice for the transport
        expected = in_process(case, model, variant, TIME_LIMIT, shield="pibt",
                              preferences="sampled")
        code, result, fleet = _run_fleet(tmp_path / name, case_args, case.num_agents,
                                         variant, model, per_process, sim=sim, agent=agent)
        try:
            assert_same_as_in_process(result, expected, code)
        except AssertionError:
            print(fleet.logs())
            raise
        if transport == "topic":
            assert result["fleet_key"]
            assert "embeddings by topic" in fleet.agents["agents_0_1_2"].output()
        total_comm += expected.comm_frequency
    assert total_comm > 0, "the cases must exercise the feature exchange"


@pytest.mark.timeout(300)
def test_ros_run_equals_in_process_where_pibt_swaps(model, tmp_path):
    """A 2-wide maze packed with robots: PIBT's swap and hindrance (config/sim.yaml's
    defaults) each change the run, and grid_sim's arbiter applies them exactly as the
    in-process one does."""
    import random

    from gatgs_ros.core.cases import random_case
    from gatgs_ros.core.grid import GridMap
    from gatgs_ros.core.maps import maze2
    from gatgs_ros.core.movingai import write_map, write_scen

    gmap = GridMap(maze2(random.Random(0), 10, 10))
    case = random_case(gmap, 8, np.random.default_rng(0), name="maze")
    map_path, scen_path = tmp_path / "maze.map", tmp_path / "maze.scen"
    write_map(gmap, map_path)
    write_scen(case, scen_path, map_path.name)
    limit = 30
    expected = in_process(case, model, "gat_gs", limit, shield="pibt", swap=True)
    assert expected.paths != in_process(case, model, "gat_gs", limit, shield="pibt",
                                        swap=False).paths
    assert expected.paths != in_process(case, model, "gat_gs", limit, shield="pibt",
                                        hindrance=False).paths
    code, result, fleet = _run_fleet(tmp_path / "run", {"map": map_path, "scen": scen_path},
                                     case.num_agents, "gat_gs", model,
                                     sim={"shield": "pibt", "time_limit": limit})
    try:
        assert result["shield_settings"]["swap"] is True
        assert result["shield_settings"]["hindrance"] is True
        assert_same_as_in_process(result, expected, code)
    except AssertionError:
        print(fleet.logs())
        raise


@pytest.mark.timeout(300)
@pytest.mark.parametrize("source", ["tasks_file", "task_seed"])
def test_lifelong_ros_run_equals_in_process(source, cases, model, tmp_path):
    """A lifelong episode: grid_sim hands out the same next goals at the same steps as the
    in-process simulator, from a task file (there and back, twice) or a seeded stream."""
    from gatgs_ros.core.tasks import task_list, task_stream

    case_args, case = cases["mid"]
    horizon = 60
    if source == "tasks_file":
        goals = [[list(g), list(s), list(g)] for s, g in zip(case.starts, case.goals)]
        path = tmp_path / "tasks.json"
        path.write_text(json.dumps({"goals": goals}))
        tasks, param = task_list({"goals": goals}, case.gmap, case.starts), str(path)
    else:
        # stream 2: the tests' untrained net reaches a second goal within the horizon
        tasks, param = task_stream(case.gmap, case.starts, case.goals, 2), 2
    expected = in_process_lifelong(case, model, "gat_gs", tasks, horizon, shield="pibt")
    assert max(len(r) for r in expected.reached) >= 2  # next goals were handed out
    code, result, fleet = _run_fleet(tmp_path / "run", case_args, case.num_agents, "gat_gs",
                                     model, sim={"shield": "pibt", "time_limit": horizon,
                                                 "lifelong": True, source: param})
    try:
        assert result["steps"] == horizon
        assert_same_as_in_process(result, expected, code)
    except AssertionError:
        print(fleet.logs())
        raise


@pytest.mark.timeout(200)
@pytest.mark.parametrize("variant, contrast", [("gat_gs", ("gat_gs", "pibt")),
                                               ("gat_gs_detour", ("gat_gs", "idle"))])
def test_idle_shield_equals_in_process(variant, contrast, cases, model, tmp_path):
    """Check grid_sim's shield:=idle (the paper's) matches the in-process run, GAT-GS-D's too."""
    case_args, case = cases["preset"]
    limit = 20
    expected = in_process(case, model, variant, limit, shield="idle")
    # What differs matters on this case: PIBT, or the static route of the paper's
    # switching instead of GAT-GS-D's detour, moves the robots elsewhere.
    other, shield = contrast
    assert expected.paths != in_process(case, model, other, limit, shield=shield).paths
    code, result, fleet = _run_fleet(tmp_path, case_args, case.num_agents, variant, model,
                                     sim={"shield": "idle", "time_limit": limit})
    try:
        assert result["shield"] == "idle"
        assert_same_as_in_process(result, expected, code)
    except AssertionError:
        print(fleet.logs())
        raise
    assert expected.comm_frequency > 0


@pytest.mark.timeout(200)
@pytest.mark.parametrize("variant", ["gat_s", "gat_gs_nos", "gat_gq", "magat_b", "gnn"])
def test_other_variants_equal_in_process(variant, cases, tmp_path):
    """Check the ablations and baselines too, the GNN's three exchange rounds included,
    with torch-free agents: the checkpoint's export, torch blocked in their processes."""
    from gatgs_ros.policy.export import export_checkpoint

    model = model_for_tests(tmp_path, variant)
    case_args, case = cases["small"]
    expected = in_process(case, model, variant, TIME_LIMIT)  # torch, from the .pt
    code, result, fleet = _run_fleet(tmp_path, case_args, case.num_agents, variant,
                                     export_checkpoint(model), agent={"inference": "numpy"},
                                     agent_env=without_torch(tmp_path))
    try:
        assert "torch-free inference" in fleet.logs()
        assert_same_as_in_process(result, expected, code)
    except AssertionError:
        print(fleet.logs())
        raise
    assert expected.comm_frequency > 0


@pytest.mark.timeout(300)
def test_pibt_baseline_over_ros_equals_in_process(cases, tmp_path):
    """``variant:=pibt``: robots that load no model and ask for nothing (torch blocked in
    their processes) give the in-process ``pibt`` baseline's episode exactly."""
    from gatgs_ros.policy.simulator import simulate
    from gatgs_ros.settings import sim_settings

    for name, per_process in (("small", 2), ("mid", None)):
        case_args, case = cases[name]
        expected = simulate(case, None, time_limit=TIME_LIMIT, settings=sim_settings())
        assert expected.variant == "pibt" and expected.comm_frequency == 0
        code, result, fleet = _run_fleet(tmp_path / name, case_args, case.num_agents, "pibt",
                                         "", per_process, sim={"shield": "pibt"},
                                         agent_env=without_torch(tmp_path))
        try:
            assert "the rule: no model, no features" in fleet.logs()
            assert_same_as_in_process(result, expected, code)
            assert result["messages_by_kind"]["feature_request"] == 0
        except AssertionError:
            print(fleet.logs())
            raise


@pytest.mark.timeout(400)
def test_run_episode_script_ten_agents_one_process_each(cases, model, tmp_path):
    """Check run_episode.sh runs 10 agent processes end to end, same as in-process.

    With its shield and preference options: the agents draw at temperature 0.5.
    """
    case_args, case = cases["preset"]
    run_dir = tmp_path / "run"
    cmd = ["bash", str(REPO / "scripts" / "run_episode.sh"), "--preset", "20x20_10",
           "--seed", "0", "--case-index", "2", "--model", str(model), "--per-process", "1",
           "--shield", "pibt", "--preferences", "sampled", "--temperature", "0.5",
           "--time-limit", str(TIME_LIMIT), "--deadline", "60", "--run-dir", str(run_dir),
           "--agent-param", "feature_timeout_s:=30.0", "--timeout", str(int(HANG_GUARD_S))]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)
    try:
        out, _ = proc.communicate(timeout=HANG_GUARD_S + 60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGTERM)
            proc.wait(30)
    pids = pids_of_run(run_dir)
    try:
        assert len(pids) == 11, out
        assert not [p for p in pids if alive(p)], "run_episode.sh left processes behind"
        result = json.loads((run_dir / "result.json").read_text())
        expected = in_process(case, model, "gat_gs", TIME_LIMIT, shield="pibt",
                              preferences="sampled", temperature=0.5)
        assert_same_as_in_process(result, expected, proc.returncode)
        # The temperature reached the agents: sim.yaml's 1.0 gives other trajectories.
        assert expected.paths != in_process(case, model, "gat_gs", TIME_LIMIT, shield="pibt",
                                            preferences="sampled", temperature=1.0).paths
        assert "communication frequency" in out and str(run_dir / "result.json") in out
        assert "shield pibt" in out
    finally:
        kill_leftovers(pids)


@pytest.mark.timeout(300)
def test_run_episode_script_cleans_up_on_interrupt(cases, model, tmp_path):
    """Check Ctrl-C (SIGINT) on run_episode.sh stops every process it started."""
    run_dir = tmp_path / "run"
    cmd = ["bash", str(REPO / "scripts" / "run_episode.sh"), "--map",
           str(cases["small"][0]["map"]), "--scen", str(cases["small"][0]["scen"]),
           "--model", str(model), "--per-process", "3", "--time-limit", "1000",
           "--step-period", "0.2", "--run-dir", str(run_dir),
           "--sim-param", "log_progress_every:=1"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)
    pids = []
    try:
        log = run_dir / "grid_sim.log"
        end = time.monotonic() + HANG_GUARD_S
        while time.monotonic() < end and not (log.is_file() and "step 2:" in log.read_text()):
            assert proc.poll() is None, proc.stdout.read()
            time.sleep(0.2)
        pids = pids_of_run(run_dir)
        assert len(pids) == 3 and all(alive(p) for p in pids)
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=120)
        assert proc.returncode == 130, out
        assert not [p for p in pids if alive(p)], "processes left after Ctrl-C"
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        kill_leftovers(pids)


def _viewed_while_dead(result, robot, first, until, fov=(7, 7)):
    """Whether another robot had ``robot`` in its FOV while it was dead."""
    paths = result["paths"]
    for t in range(first, min(until, len(paths[robot]) - 1)):
        r0, c0 = paths[robot][t]
        for i, path in enumerate(paths):
            if i != robot and abs(path[t][0] - r0) <= fov[0] // 2 \
                    and abs(path[t][1] - c0) <= fov[1] // 2:
                return True
    return False


@pytest.mark.timeout(400)
def test_killed_agent_does_not_stall_and_a_restart_rejoins(cases, model, tmp_path):
    """Check a SIGKILLed robot stays, is recorded, and its restart rejoins the episode."""
    case_args, case = cases["small"]
    victim = 2
    others = [i for i in range(case.num_agents) if i != victim]
    sim = {"time_limit": 2000, "step_deadline_s": 3.0, "step_period_s": 0.1,
           "log_progress_every": 1}
    with Fleet(tmp_path, case_args, sim,
               {"variant": "gat_g", "model": model, "feature_timeout_s": 0.5}) as fleet:
        grid = fleet.start_sim()
        first = fleet.start_agents([victim], tag="victim")
        fleet.start_agents(others)
        assert grid.wait_for(r"step 3:"), fleet.logs()
        first.kill(signal.SIGKILL)
        missed = grid.wait_for(rf"step (\d+): no action from robots \[{victim}\]")
        assert missed, fleet.logs()
        fleet.start_agents([victim], tag="restarted")
        rejoined = grid.wait_for(rf"robot {victim} rejoined at step (\d+)")
        assert rejoined, fleet.logs()
        rejoin_step = int(rejoined.group(1))
        assert grid.wait_for(rf"step {rejoin_step + 5}:"), fleet.logs()
        grid.kill(signal.SIGINT)
        assert fleet.wait_sim() == 1
        result = fleet.result()
    assert result["message"].startswith("interrupted")
    lost = {x["robot"]: x for x in result["lost_robots"]}
    assert list(lost) == [victim], result["lost_robots"]
    record = lost[victim]
    dead_from = record["first_missed_step"]
    assert dead_from == int(missed.group(1)) >= 3
    assert record["rejoined"][0]["step"] == rejoin_step and not record["lost_at_end"]
    path = result["paths"][victim]
    assert all(c == path[dead_from] for c in path[dead_from:rejoin_step + 1]), \
        "a dead robot must stay where it died"
    assert result["steps"] > rejoin_step + 4, "the episode went on after the rejoin"
    if _viewed_while_dead(result, victim, dead_from, rejoin_step):
        assert result["requests"]["timed_out"] >= 1
    check = result["cross_check"]
    assert not check["received_not_served"]


class FakeRobot:
    """Robot ``robot`` of the case played by the test, and a troublemaker.

    It answers every sense with "stay" and a made-up ``served_to`` (which the
    cross-check must catch), never answers its feature service (requests to it
    time out), and from step 2 on sends into robot 0's topic a second instance's
    action, a stale step and an unknown id, plus an action on /robot_99/action.
    It also asks robot 0 for a past step's features, which must be refused.
    """

    def __init__(self, context, robot: int):
        from gatgs_msgs.msg import RobotAction, RobotSense
        from gatgs_msgs.srv import GetFeatures
        from rclpy.callback_groups import ReentrantCallbackGroup
        from rclpy.task import Future

        from gatgs_ros.ros import protocol

        self.robot = robot
        self.episode = ""
        self.RobotAction = RobotAction
        # It poses as robot `robot`'s agent node: grid_sim waits for that node's endpoints.
        self.node = rclpy.create_node("agent", namespace=protocol.robot_namespace(robot),
                                      context=context)
        qos = protocol.step_qos(10)
        self.own = self.node.create_publisher(RobotAction, protocol.action_topic(robot), qos)
        self.into_0 = self.node.create_publisher(RobotAction, protocol.action_topic(0), qos)
        self.stranger = self.node.create_publisher(RobotAction, protocol.action_topic(99), qos)
        group = ReentrantCallbackGroup()  # the silent service must not block the rest
        self.node.create_subscription(RobotSense, protocol.sense_topic(robot), self._sense, qos,
                                      callback_group=group)
        self.never = Future()

        async def silent(request, response):
            await self.never
            return response

        self.node.create_service(GetFeatures, protocol.features_service(robot), silent,
                                 callback_group=group)
        self.client = self.node.create_client(GetFeatures, protocol.features_service(0),
                                              callback_group=group)
        self.refusals = []
        self.GetFeatures = GetFeatures

    def _action(self, step, robot, instance, served=()):
        return self.RobotAction(episode_id=self.episode, step=step, robot_id=robot, action=4,
                                mode=0, served_to=list(served), instance_id=instance)

    def _sense(self, msg):
        step = int(msg.step)
        self.episode = msg.episode_id  # it reads the episode id, as anyone on the domain can
        self.own.publish(self._action(step, self.robot, "fake-robot",
                                      served=[0] if step > 0 else []))
        if msg.final or step < 2:
            return
        self.into_0.publish(self._action(step, 0, "impostor"))
        self.into_0.publish(self._action(step - 1, 0, "impostor"))
        self.into_0.publish(self._action(step, 99, "stranger"))
        self.stranger.publish(self._action(step, 99, "stranger"))
        if self.client.service_is_ready() and len(self.refusals) < 3:
            # Step - 2 is surely past for robot 0 (step - 1 closed with its action).
            fut = self.client.call_async(self.GetFeatures.Request(
                episode_id=self.episode, step=step - 2, requester_id=self.robot))
            fut.add_done_callback(lambda f: self.refusals.append(f.result()))


@pytest.mark.timeout(300)
def test_fake_node_is_rejected_and_timeouts_are_counted(cases, model, tmp_path, rclpy_context):
    """Check duplicate id, stale step, unknown robot, silent peer and cross-check lies."""
    from rclpy.executors import SingleThreadedExecutor

    case_args, case = cases["small"]
    fake_id = case.num_agents - 1
    sim = {"time_limit": 15, "step_deadline_s": 30.0, "step_period_s": 0.1,
           "graph_scan_period_s": 0.2}
    fake = FakeRobot(rclpy_context, fake_id)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(fake.node)
    try:
        with Fleet(tmp_path, case_args, sim,
                   {"variant": "gat_g", "model": model, "feature_timeout_s": 0.5}) as fleet:
            fleet.start_sim()
            fleet.start_agents(list(range(fake_id)))
            end = time.monotonic() + HANG_GUARD_S
            while fleet.sim.popen.poll() is None and time.monotonic() < end:
                executor.spin_once(timeout_sec=0.05)
            assert fleet.wait_sim(10) in (0, 1), fleet.logs()
            result = fleet.result()
    finally:
        executor.shutdown()
        fake.node.destroy_node()
    rejected = result["rejected"]["by_reason"]
    assert rejected["duplicate_id"] >= 1 and rejected["stale_step"] >= 1, rejected
    assert rejected["unknown_robot"] >= 2, rejected
    assert any(s["topic_robot"] is None for s in result["rejected"]["samples"])
    assert fake.refusals and all(not r.ok for r in fake.refusals)
    # Robots that asked the silent fake for features timed out, and decided anyway.
    assert result["requests"]["timed_out"] >= 1
    assert result["requests"]["failed"] >= result["requests"]["timed_out"]
    assert not result["lost_robots"]
    check = result["cross_check"]
    assert not check["consistent"]
    assert any(row[1] == 0 and row[2] == fake_id for row in check["served_not_received"])
    assert not check["received_not_served"]


def _run_alone(exe, params, timeout=120):
    args = [str(BIN / exe), "--ros-args"]
    for key, value in params.items():
        args += ["-p", f"{key}:={value}"]
    done = subprocess.run(args, capture_output=True, text=True, timeout=timeout)
    return done.returncode, done.stdout + done.stderr


@pytest.mark.timeout(300)
def test_bad_parameters_end_with_one_clear_line(model, tmp_path):
    """Check a missing model, FOV mismatch, unknown robot id, bad case, shield, preference
    rule, preconnect choice, fleet key file, episode id, result folder or lifelong task
    source exit 2 with one FATAL line."""
    base = {"preset": "20x20_10", "robot_id": 0}
    short_key = tmp_path / "short.key"
    short_key.write_text("tiny\n")
    runs = [
        ("agent", {**base, "model": tmp_path / "missing.pt"}, "model file not found"),
        ("agent", {**base, "model": model, "fov": "[5, 5]"}, "does not fit"),
        ("agent", {"preset": "20x20_10", "robot_id": 12, "model": model},
         "robot id 12 is not in the case"),
        ("agent", {"robot_id": 1, "model": model}, "no goal"),
        ("grid_sim", {"preset": "nope"}, "bad case"),
        ("grid_sim", {"map": tmp_path / "none.map", "scen": tmp_path / "none.scen"},
         "bad case"),
        ("grid_sim", {"preset": "20x20_10", "shield": "coin"}, "shield must be one of"),
        ("agent", {**base, "model": model, "temperature": -1},
         "temperature must be a finite number > 0"),
        ("agent", {**base, "model": model, "preferences": "best"},
         "preferences must be one of"),
        ("agent", {**base, "model": model, "preference_seed": -5},
         "seed must be an integer >= 0"),
        ("agent", {**base, "model": model, "distance_weight": -2.0},
         "distance_weight must be a finite number >= 0"),
        ("agent", {**base, "model": model, "preconnect": "some"}, "preconnect must be one of"),
        ("agent", {**base, "variant": "pibt", "model": model}, "variant pibt runs no model"),
        ("agent", {**base, "model": model, "fleet_key_file": tmp_path / "no.key"},
         "cannot read the fleet key file"),
        ("grid_sim", {"preset": "20x20_10", "fleet_key_file": short_key},
         "a fleet key needs at least 16 bytes"),
        ("grid_sim", {"preset": "20x20_10", "episode_id": "'a b'"}, "episode_id must be"),
        ("agent", {**base, "model": model, "episode_id": "'x/y'"}, "episode_id must be"),
        ("grid_sim", {"preset": "20x20_10", "result_file": short_key / "r.json"},
         "cannot create the result's folder"),
        ("grid_sim", {"preset": "20x20_10", "lifelong": True}, "needs time_limit"),
        ("grid_sim", {"preset": "20x20_10", "tasks_file": short_key}, "for lifelong:=true"),
        ("grid_sim", {"preset": "20x20_10", "lifelong": True, "time_limit": 9,
                      "tasks_file": short_key}, "bad tasks_file"),
    ]
    with ThreadPoolExecutor(4) as pool:  # each refuses at once: a few at a time
        outcomes = list(pool.map(lambda run: _run_alone(run[0], run[1]), runs))
    for (exe, params, needle), (code, out) in zip(runs, outcomes):
        fatal = [line for line in out.splitlines() if "FATAL" in line]
        assert code == 2, (exe, params, out)
        assert len(fatal) == 1 and needle in fatal[0], (exe, params, out)
        assert "Traceback" not in out


@pytest.mark.timeout(300)
def test_robots_announce_their_action_topic_only_once_ready(cases, model, tmp_path,
                                                            rclpy_context):
    """Check an agent shows its action publisher only once bound, mapped and connected.

    grid_sim starts step 0 when it sees every robot's action publisher, so a robot
    still waiting for its episode must not show one; once grid_sim is up, the robots
    bind, announce themselves, and the episode runs as the in-process one does.
    """
    from gatgs_ros.ros import protocol

    case_args, case = cases["small"]
    observer = rclpy.create_node("observer", context=rclpy_context)
    executor = rclpy.executors.SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(observer)

    def endpoints(topic, kind):
        executor.spin_once(timeout_sec=0.05)
        info = observer.get_publishers_info_by_topic if kind == "pub" \
            else observer.get_subscriptions_info_by_topic
        return [e for e in info(topic) if e.node_name == "agent"]

    try:
        with Fleet(tmp_path, case_args, CALM_SIM,
                   {"variant": "gat_gs", "model": model, **CALM_AGENT}) as fleet:
            fleet.start_agents(list(range(case.num_agents)))
            end = time.monotonic() + HANG_GUARD_S
            while len(endpoints(protocol.sense_topic(0), "sub")) < 1 and \
                    time.monotonic() < end:
                pass
            assert endpoints(protocol.sense_topic(0), "sub"), fleet.logs()
            time.sleep(2.0)  # long enough for a publisher made at start to show
            shown = [i for i in range(case.num_agents)
                     if endpoints(protocol.action_topic(i), "pub")]
            assert shown == [], fleet.logs()
            fleet.start_sim()
            code = fleet.wait_sim()
            assert fleet.result_file.is_file(), fleet.logs()
            result = fleet.result()
    finally:
        executor.shutdown()
        observer.destroy_node()
    assert result["startup_missing"] == []
    assert_same_as_in_process(result, in_process(case, model, "gat_gs", TIME_LIMIT), code)


@pytest.mark.timeout(200)
def test_startup_timeout_fails_the_episode_and_names_the_missing(tmp_path):
    """Check grid_sim gives up on robots that never connect: exit 1, ids in the result."""
    result_file = tmp_path / "r.json"
    code, out = _run_alone("grid_sim", {"preset": "20x20_10", "time_limit": 10,
                                        "startup_timeout_s": 1.0,
                                        "result_file": result_file})
    assert code == 1, out
    result = json.loads(result_file.read_text())
    assert result["startup_missing"] == list(range(10)) and not result["success"]
    assert result["steps"] == 0 and "never connected" in result["message"]


@pytest.mark.timeout(200)
@pytest.mark.parametrize("option, value, line", [
    ("--model", "missing.pt", "an agent refused its parameters: model file not found"),
    ("--agent-param", "feature_timout_s:=1.0",
     "an agent refused its parameters: unknown parameter of agent: 'feature_timout_s'"),
    ("--sim-param", "shield:=coin", "grid_sim stopped: bad shield: shield must be one of"),
])
def test_run_episode_script_reports_a_node_refusing_its_parameters(cases, tmp_path, option,
                                                                   value, line):
    """Check run_episode.sh stops at once with exit 2 and the node's FATAL line, once.

    Three agent processes each log the same FATAL line; the script says it in one
    line of its own (it used to print one per process, and "no result" after it).
    """
    run_dir = tmp_path / "run"
    value = str(tmp_path / value) if option == "--model" else value
    cmd = ["bash", str(REPO / "scripts" / "run_episode.sh"), "--map",
           str(cases["small"][0]["map"]), "--scen", str(cases["small"][0]["scen"]),
           "--model", "untrained", option, value, "--per-process", "2",
           "--time-limit", "10", "--run-dir", str(run_dir)]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=HANG_GUARD_S)
    assert done.returncode == 2, done.stdout + done.stderr
    lines = done.stderr.strip().splitlines()
    assert lines[-1].startswith(f"run_episode.sh: {line}"), done.stderr
    assert len(lines) == 2 and "FATAL" not in done.stderr, done.stderr  # its banner + that
    assert not [p for p in pids_of_run(run_dir) if alive(p)]
