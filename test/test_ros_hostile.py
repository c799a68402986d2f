"""Hostile but fair input to live nodes: fuzzed messages, spoofed senses, intruders
without the fleet key, a second episode on the same domain.

Every probe of issue 16 that needed live nodes is a test here.  Isolated domain and
loopback discovery come from conftest; every process is started in its own session
and stopped in ``finally``/``with``, and each test checks none is left.  Deadlines
and hang guards are generous; nothing asserts on timing: the random payloads and the
number sent are fixed, only when they arrive varies.
"""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.ros
rclpy = pytest.importorskip("rclpy")
sys.path.insert(0, str(Path(__file__).resolve().parent))

from ros_support import (  # noqa: E402
    CALM_AGENT, CALM_STEP_DEADLINE_S, HANG_GUARD_S, REPO, Fleet, alive,
    assert_same_as_in_process, in_process, kill_leftovers, pids_of_run, same_paths,
    transfers_per_agent, write_case,
)

TIME_LIMIT = 30
CALM_SIM = {"time_limit": TIME_LIMIT, "step_deadline_s": CALM_STEP_DEADLINE_S}


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    """A small dense case (robots see and ask each other): (case args, case)."""
    map_path, scen_path, case = write_case(tmp_path_factory.mktemp("cases"), 10, 10, 5, 3, "small")
    return {"map": map_path, "scen": scen_path}, case


@pytest.fixture
def key_file(tmp_path):
    path = tmp_path / "fleet.key"
    path.write_text("c2VjcmV0LW9mLXRoaXMtZmxlZXQtb25seS0wMTIzNDU2Nzg5\n")
    return path


def _pids(fleet):
    return [p.popen.pid for p in [fleet.sim, *fleet.agents.values()] if p is not None]


def _assert_no_process_left(pids):
    try:
        assert not [p for p in pids if alive(p)], "processes left behind"
    finally:
        kill_leftovers(pids)


class Intruder:
    """A node of the test on the fleet's domain: it sees what anyone on it can see.

    It follows ``/episode_status`` (the episode id and step are public) and each
    robot's sense and action topics, and may publish and serve on any of them.
    """

    def __init__(self, context, num_robots: int, name: str = "intruder"):
        from gatgs_msgs.msg import EpisodeStatus, RobotAction, RobotSense
        from gatgs_msgs.srv import GetFeatures
        from rclpy.callback_groups import ReentrantCallbackGroup
        from rclpy.executors import SingleThreadedExecutor

        from gatgs_ros.ros import protocol

        self.protocol = protocol
        self.EpisodeStatus, self.RobotAction = EpisodeStatus, RobotAction
        self.RobotSense, self.GetFeatures = RobotSense, GetFeatures
        self.node = rclpy.create_node(name, context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.group = ReentrantCallbackGroup()
        self.n = num_robots
        self.status = None
        qos = protocol.step_qos(10)
        self.qos = qos
        self.node.create_subscription(EpisodeStatus, protocol.STATUS_TOPIC, self._on_status,
                                      protocol.latched_qos(8))
        self.sense_pubs = {k: self.node.create_publisher(RobotSense, protocol.sense_topic(k),
                                                         qos) for k in range(num_robots)}
        self.action_pubs = {k: self.node.create_publisher(RobotAction,
                                                          protocol.action_topic(k), qos)
                            for k in range(num_robots)}

    def _on_status(self, msg):
        if self.status is None or msg.started_s == self.status.started_s:
            self.status = msg

    @property
    def episode(self) -> str:
        return self.status.episode_id if self.status is not None else ""

    def follow_senses(self, callback):
        """Call ``callback(robot, msg)`` for every sense grid_sim sends."""
        self.sense_subs = [self.node.create_subscription(
            self.RobotSense, self.protocol.sense_topic(k), lambda msg, k=k: callback(k, msg),
            self.qos, callback_group=self.group) for k in range(self.n)]

    def follow_actions(self, callback):
        """Call ``callback(robot, msg)`` for every action a robot publishes."""
        self.following_actions = True
        for k in range(self.n):
            self.node.create_subscription(
                self.RobotAction, self.protocol.action_topic(k),
                lambda msg, k=k: callback(k, msg), self.qos, callback_group=self.group)

    sense_subs: list = []
    following_actions = False

    def wait_for_sim(self, fleet):
        """Spin until grid_sim is matched with every endpoint of this node (hang-guarded).

        Called after grid_sim started and before the agents do, so nothing of the
        episode (step 0 waits for the agents) happens before the intruder listens.
        """
        def matched():
            return self.status is not None and \
                all(s.get_publisher_count() >= 1 for s in self.sense_subs) and \
                all(p.get_subscription_count() >= 1 + self.following_actions
                    for p in self.action_pubs.values())
        end = time.monotonic() + HANG_GUARD_S
        while not matched() and fleet.sim.popen.poll() is None and time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.05)
        assert matched(), fleet.logs()

    def spin_until_done(self, fleet, tick=None):
        """Spin (calling ``tick()`` each turn) until grid_sim exits; return its code."""
        end = time.monotonic() + HANG_GUARD_S
        while fleet.sim.popen.poll() is None and time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.02)
            if tick is not None:
                tick()
        return fleet.wait_sim(10)

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()


class Fuzzer:
    """Random RobotAction, RobotSense and GetFeatures payloads, a fixed number of each.

    Every field is drawn over its whole type's range or just around the current
    step and robot ids, with the real episode id half of the time (an intruder can
    read it) and NaN, infinities and odd strings among the floats and ids.
    """

    def __init__(self, intruder: Intruder, seed: int, per_kind: int):
        self.x = intruder
        self.rng = np.random.default_rng(seed)
        self.left = {"action": per_kind, "sense": per_kind, "request": per_kind}
        self.sent = {kind: 0 for kind in self.left}
        self.clients = {k: intruder.node.create_client(
            intruder.GetFeatures, intruder.protocol.features_service(k),
            callback_group=intruder.group) for k in range(intruder.n)}
        self.stranger = intruder.node.create_publisher(
            intruder.RobotAction, intruder.protocol.action_topic(42), intruder.qos)
        self.stranger_sent = False

    # Random values of each wire type.
    def _u(self, bits):
        r = self.rng.random()
        if r < 0.5:
            return int(self.rng.integers(0, 12))
        if r < 0.8:
            return int(self.rng.integers(0, 2 ** bits))
        return 2 ** bits - 1

    def _i32(self):
        return int(self.rng.choice([-1, 0, 1, 3, 9, 2 ** 31 - 1, -2 ** 31,
                                    int(self.rng.integers(-50, 50))]))

    def _f(self):
        return float(self.rng.choice([np.nan, np.inf, -np.inf, -1.0, 0.0, 1e-3, 0.5, 7.0,
                                      3e38]))

    def _ids(self, bits=32):
        return [self._u(bits) for _ in range(int(self.rng.integers(0, 9)))]

    def _text(self):
        return str(self.rng.choice(["", "a", "x" * 200, "héllo wörld", "😀" * 5,
                                    "robot_0 ; rm -rf /", "\t\n"]))

    def _episode(self):
        return self.x.episode if self.rng.random() < 0.5 else self._text()

    def _step(self):
        now = int(self.x.status.step) if self.x.status is not None else 0
        return int(self.rng.choice([now, now + 1, now + 3, now - 1 if now else 0,
                                    self._u(32)]))

    def action(self, robot):
        return self.x.RobotAction(
            episode_id=self._episode(), step=self._step(),
            robot_id=robot if self.rng.random() < 0.7 else self._u(32),
            action=self._u(8), preferences=self._ids(8)[:6] if self.rng.random() < 0.5
            else [int(a) for a in self.rng.permutation(5)], mode=self._u(8),
            received_from=self._ids(), requests_sent=self._u(32),
            requests_failed=self._u(32), requests_timed_out=self._u(32),
            served_to=self._ids(), decide_s=self._f(), instance_id=self._text(),
            rejected=self._u(32), signature=bytes(self.rng.integers(0, 256, 32,
                                                                    dtype=np.uint8)))

    def sense(self, robot):
        size = int(self.rng.integers(0, 60))
        return self.x.RobotSense(
            episode_id=self._episode(), step=self._step(),
            robot_id=robot if self.rng.random() < 0.7 else self._u(32),
            row=self._i32(), col=self._i32(), goal_row=self._i32(), goal_col=self._i32(),
            fov_height=self._u(16), fov_width=self._u(16),
            fov_obstacles=[int(v) for v in self.rng.integers(0, 256 if self.rng.random() < 0.3
                                                             else 2, size)],
            visible_ids=self._ids(), visible_drow=[self._i32() for _ in range(3)],
            visible_dcol=[self._i32() for _ in range(3)], deadline_s=self._f(),
            final=bool(self.rng.random() < 0.1))

    def request(self):
        return self.x.GetFeatures.Request(
            episode_id=self._episode(), step=self._step(), requester_id=self._u(32),
            exchange_round=self._u(8))

    def tick(self):
        """Send one message of each kind that has some left, while the episode runs."""
        x = self.x
        if x.status is None or x.status.state != x.EpisodeStatus.STATE_RUNNING:
            return
        robot = int(self.rng.integers(0, x.n))
        if self.left["action"]:
            x.action_pubs[robot].publish(self.action(robot))
            self.left["action"] -= 1
            self.sent["action"] += 1
        # A sense sent before this robot's subscription matched the fuzzer's publisher
        # would be lost (volatile): send to matched robots only.
        if self.left["sense"] and x.sense_pubs[robot].get_subscription_count() > 0:
            x.sense_pubs[robot].publish(self.sense(robot))
            self.left["sense"] -= 1
            self.sent["sense"] += 1
        client = self.clients[robot]
        if self.left["request"] and client.service_is_ready():
            client.call_async(self.request())
            self.left["request"] -= 1
            self.sent["request"] += 1

    def tick_stranger(self):
        """Send one message on a robot's topic the case does not have, once grid_sim listens."""
        x = self.x
        if not self.stranger_sent and self.stranger.get_subscription_count() > 0:
            self.stranger.publish(x.RobotAction(episode_id=x.episode, step=0, robot_id=42,
                                                action=4, instance_id="stranger"))
            self.stranger_sent = True


@pytest.mark.timeout(400)
def test_fuzzed_messages_never_take_the_episode_down(small, model, tmp_path, rclpy_context):
    """Check random actions, senses and feature requests at live nodes: the episode ends.

    Probes 1 and 5 of issue 16: an out-of-range action killed grid_sim, absurd
    counters were printed as facts, a one-shot on a stranger's topic was never
    counted.  Here every node survives, the result is written, the junk is counted
    by reason on both sides, and no process is left.
    """
    case_args, case = small
    # Paced and long enough (6 s) for the fuzzer and the agents to discover each
    # other while the episode runs (seconds on a loaded machine).
    sim = {"time_limit": 60, "step_deadline_s": 5.0, "step_period_s": 0.1,
           "graph_scan_period_s": 0.2, "keep_rejections": 1000}
    agent = {"variant": "gat_g", "model": model, "feature_timeout_s": 1.0}
    intruder = Intruder(rclpy_context, case.num_agents, "fuzzer")
    fuzzer = Fuzzer(intruder, seed=16, per_kind=150)

    def tick():
        fuzzer.tick()
        fuzzer.tick_stranger()

    pids = []
    try:
        with Fleet(tmp_path, case_args, sim, agent) as fleet:
            fleet.start_sim()
            intruder.wait_for_sim(fleet)
            fleet.start_agents(list(range(case.num_agents)))
            pids = _pids(fleet)
            code = intruder.spin_until_done(fleet, tick)
            assert code in (0, 1), fleet.logs()
            assert fleet.result_file.is_file(), fleet.logs()
            result = fleet.result()
            logs = fleet.logs()
    finally:
        intruder.close()
    _assert_no_process_left(pids)
    assert "Traceback" not in logs, logs
    assert result["steps"] >= 1 and result["exit_code"] == code
    rejected = result["rejected"]["by_reason"]
    # The fuzzer's actions all reached grid_sim while it ran.
    assert fuzzer.sent["action"] > 0
    malformed = ("bad_action", "bad_mode", "bad_ids", "bad_counters", "bad_value",
                 "bad_instance")
    assert sum(rejected[r] for r in malformed) > 0, rejected
    assert rejected["other_episode"] > 0 and rejected["unknown_robot"] > 0, rejected
    # Counters are only ever summed from accepted reports, so none is absurd.
    assert result["requests"]["sent"] < 2 ** 32 - 1
    assert all(v >= 0 for v in result["messages_by_kind"].values())
    # The robots counted the senses and requests they refused.
    assert fuzzer.sent["sense"] > 0 and fuzzer.sent["request"] > 0, fuzzer.sent
    assert sum(result["rejected_by_robots"]) > 0, (result["rejected_by_robots"], fuzzer.sent)
    # The stranger's topic is on record with its publisher, and its message counted.
    strangers = {s["topic"]: s for s in result["strangers"]}
    assert "/robot_42/action" in strangers, result["strangers"]
    assert "/fuzzer" in strangers["/robot_42/action"]["publishers"]
    if fuzzer.stranger_sent:
        assert any(s["topic_robot"] is None and s["robot_id"] == 42
                   for s in result["rejected"]["samples"]), result["rejected"]["samples"]


@pytest.mark.timeout(300)
def test_a_spoofed_future_sense_does_not_make_a_robot_skip_a_step(small, model, tmp_path,
                                                                  rclpy_context):
    """Check a robot fed made-up senses of future steps after every real one keeps step.

    Probe 5 of issue 16: a spoofed future RobotSense made the robot skip the real
    steps up to it.  The spoofer copies every real sense (episode id included)
    with steps the episode has not reached: two in a row, 1000 ahead, which once
    would have made the robot jump (a spoof of the very next step is believed
    without a fleet key, so a spoofer that may lag stays well ahead of it); the
    run must still equal the in-process one exactly.
    """
    case_args, case = small
    expected = in_process(case, model, "gat_gs", TIME_LIMIT)
    intruder = Intruder(rclpy_context, case.num_agents, "spoofer")
    spoofed = []
    mark = 123.25  # the spoofs' deadline: the spoofer hears its own and skips them

    def spoof(robot, msg):
        if msg.final or msg.deadline_s == mark:
            return
        real = int(msg.step)
        msg.deadline_s = mark
        for step in (real + 1000, real + 1001):
            msg.step = step
            intruder.sense_pubs[robot].publish(msg)
            spoofed.append((robot, step))

    intruder.follow_senses(spoof)
    pids = []
    try:
        with Fleet(tmp_path, case_args, CALM_SIM,
                   {"variant": "gat_gs", "model": model, **CALM_AGENT}) as fleet:
            fleet.start_sim()
            intruder.wait_for_sim(fleet)
            fleet.start_agents(list(range(case.num_agents)))
            pids = _pids(fleet)
            code = intruder.spin_until_done(fleet)
            result = fleet.result()
            try:
                assert_same_as_in_process(result, expected, code)
            except AssertionError:
                print(fleet.logs())
                raise
    finally:
        intruder.close()
    _assert_no_process_left(pids)
    assert len(spoofed) >= case.num_agents * 2
    assert expected.comm_frequency > 0


@pytest.mark.timeout(300)
@pytest.mark.parametrize("transport", ["service", "topic"])
def test_an_intruder_without_the_fleet_key_changes_nothing(transport, small, model, tmp_path,
                                                           key_file, rclpy_context):
    """Check well-formed but unsigned actions, replies, senses and statuses are rejected.

    With a fleet key set on every node, the intruder (no key) republishes each
    robot's action with another action (unsigned, or with the real signature that
    no longer fits), serves every robot's feature service with made-up features
    (an impostor server beside the real one), forges a sense after every real one
    and announces the episode's end; with the embeddings on topics it also
    publishes a made-up embedding of each robot's step on its topic.  The result
    equals the in-process run and every forgery is counted.
    """
    from gatgs_msgs.msg import Embedding

    from gatgs_ros.ros import protocol

    case_args, case = small
    expected = in_process(case, model, "gat_gs", TIME_LIMIT)
    intruder = Intruder(rclpy_context, case.num_agents)
    forged = {"action": 0, "sense": 0, "reply": 0, "status": 0, "embedding": 0}
    embedding_pubs = {} if transport == "service" else {
        k: intruder.node.create_publisher(Embedding, protocol.embedding_topic(k),
                                          protocol.latched_qos(10))
        for k in range(case.num_agents)}

    def tamper_action(robot, msg):
        if msg.instance_id.startswith("intruder"):  # its own copies come back
            return
        signature = bytes(msg.signature)
        msg.action = (msg.action + 1) % 5
        msg.instance_id = "intruder"
        msg.signature = b"" if forged["action"] % 2 else signature
        intruder.action_pubs[robot].publish(msg)
        forged["action"] += 1

    def forge_sense(robot, msg):
        if not len(msg.signature):
            return  # its own forgery
        if robot in embedding_pubs:
            embedding_pubs[robot].publish(Embedding(
                episode_id=msg.episode_id, step=msg.step, robot_id=robot, exchange_round=0,
                features=[0.5] * 64))
            forged["embedding"] += 1
        msg.row = max(0, msg.row - 1)
        msg.signature = b""
        intruder.sense_pubs[robot].publish(msg)
        forged["sense"] += 1

    def impostor(robot):
        def serve(request, response):
            response.episode_id = request.episode_id
            response.ok, response.step, response.robot_id = True, request.step, robot
            response.requester_id = request.requester_id
            response.exchange_round = request.exchange_round
            response.features = [0.0] * 128
            forged["reply"] += 1
            return response
        return serve

    intruder.follow_actions(tamper_action)
    intruder.follow_senses(forge_sense)
    for k in range(case.num_agents):
        intruder.node.create_service(intruder.GetFeatures, protocol.features_service(k),
                                     impostor(k), callback_group=intruder.group)
    status_pub = intruder.node.create_publisher(intruder.EpisodeStatus, protocol.STATUS_TOPIC,
                                                protocol.latched_qos())

    def forge_end():
        status = intruder.status
        if forged["status"] or status is None or status.state != 1 or status.step < 2:
            return
        status.state, status.message, status.signature = 2, "over (forged)", b""
        status_pub.publish(status)
        forged["status"] += 1

    keyed = {"fleet_key_file": key_file}
    agent = {"variant": "gat_gs", "model": model, **CALM_AGENT, **keyed,
             "embedding_transport": transport}
    # Paced, so the intruder has discovered every robot's action topic well before the
    # short episode ends (a fast one could finish before the intruder hears anything).
    paced = {"step_period_s": 0.3}
    pids = []
    try:
        with Fleet(tmp_path, case_args, {**CALM_SIM, **keyed, **paced}, agent) as fleet:
            fleet.start_sim()
            intruder.wait_for_sim(fleet)
            fleet.start_agents(list(range(case.num_agents)))
            pids = _pids(fleet)
            code = intruder.spin_until_done(fleet, forge_end)
            result = fleet.result()
            logs = fleet.logs()
            agent_log = "".join(p.output() for p in fleet.agents.values())
    finally:
        intruder.close()
    _assert_no_process_left(pids)
    try:
        assert result["fleet_key"] and result["shield"] == expected.shield
        assert same_paths(result["paths"]) == same_paths(expected.paths)
        assert result["transfers_per_agent"] == transfers_per_agent(expected)
        assert result["success"] == expected.success
        assert code == (0 if expected.success else 1)
        assert result["requests"]["failed"] == result["requests"]["timed_out"] == 0
        assert not result["lost_robots"] and result["cross_check"]["consistent"]
        rejected = result["rejected"]["by_reason"]
        # Every forged action was rejected, but those of the final report round that came
        # after grid_sim had closed the episode (one per robot at most).
        counted = rejected["unsigned"] + rejected["bad_signature"]
        assert forged["action"] - case.num_agents <= counted <= forged["action"], forged
        assert rejected["unsigned"] > 0 and rejected["bad_signature"] > 0, rejected
        assert sum(v for r, v in rejected.items()
                   if r not in ("unsigned", "bad_signature")) == 0, rejected
        # Each robot rejected the forged senses (and the forged end, and impostor replies
        # that came first); it cannot count what arrived after the real reply.
        assert forged["sense"] > 0 and forged["status"] == 1
        assert sum(result["rejected_by_robots"]) >= forged["sense"] // 2
        assert all(n > 0 for n in result["rejected_by_robots"])
        if transport == "topic":  # a made-up embedding near the step asked is refused
            assert forged["embedding"] > 0 and "): embedding on robot" in agent_log
    except AssertionError:
        print(logs)
        raise
    assert expected.comm_frequency > 0


def _run_script(args, env):
    return subprocess.Popen(["bash", str(REPO / "scripts" / "run_episode.sh"), *map(str, args)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, env=env)


@pytest.mark.timeout(500)
def test_two_episodes_on_one_domain_never_mix(model, tmp_path):
    """Check two run_episode.sh on one ROS_DOMAIN_ID: solo results, or one exits 2 clearly.

    Probe 2 of issue 16: fleet A's agents drove fleet B's grid_sim, which reported
    an ordinary failure.  B starts while A runs (A steps slowly): the later
    grid_sim must stop with one clear line naming A's episode, A must note it, and
    A's result must be its solo one.  A run that does finish gives its solo result.
    """
    from gatgs_ros.presets import generate_cases

    cases = generate_cases("20x20_10", 2, 0)
    env = dict(os.environ)  # the same ROS_DOMAIN_ID (conftest's) for both runs
    runs, procs = {}, {}
    for name, index in (("A", 0), ("B", 1)):
        run_dir = tmp_path / name
        runs[name] = run_dir
        args = ["--preset", "20x20_10", "--seed", "0", "--case-index", index, "--model", model,
                "--per-process", "5", "--time-limit", TIME_LIMIT, "--deadline", "60",
                "--agent-param", "feature_timeout_s:=30.0", "--run-dir", run_dir,
                "--timeout", int(HANG_GUARD_S)]
        if name == "A":
            args += ["--step-period", "0.2"]
        procs[name] = _run_script(args, env)
        if name == "A":  # B starts once A's grid_sim is up
            log = run_dir / "grid_sim.log"
            end = time.monotonic() + HANG_GUARD_S
            while time.monotonic() < end and procs["A"].poll() is None and not (
                    log.is_file() and "grid_sim started" in log.read_text()):
                time.sleep(0.1)
    outputs, pids = {}, []
    try:
        for name, proc in procs.items():
            outputs[name] = proc.communicate(timeout=HANG_GUARD_S + 60)
        pids = [p for run_dir in runs.values() for p in pids_of_run(run_dir)]
        assert not [p for p in pids if alive(p)], "processes left behind"
    finally:
        for proc in procs.values():
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
        kill_leftovers(pids)
    codes = {name: proc.returncode for name, proc in procs.items()}
    assert sorted(codes.values()) != [2, 2], outputs
    results = {}
    for name, index in (("A", 0), ("B", 1)):
        out, err = outputs[name]
        if codes[name] == 2:
            last = err.strip().splitlines()[-1]
            assert last.startswith("run_episode.sh: grid_sim stopped: another grid_sim runs "
                                   "episode "), err
            continue
        result = json.loads((runs[name] / "result.json").read_text())
        results[name] = result
        expected = in_process(cases[index], model, "gat_gs", TIME_LIMIT)
        assert same_paths(result["paths"]) == same_paths(expected.paths), name
        assert result["transfers_per_agent"] == transfers_per_agent(expected), name
        assert codes[name] == (0 if expected.success else 1)
        assert result["cross_check"]["consistent"] and not result["lost_robots"]
        # Whatever of the other fleet reached it was rejected as another episode's.
        assert sum(v for r, v in result["rejected"]["by_reason"].items()
                   if r != "other_episode") == 0
    if codes["B"] == 2:
        # Both said so: B named A's episode, A recorded B's.
        assert results["A"]["episode_id"] in outputs["B"][1].strip().splitlines()[-1]
        assert [o["this_one_stopped"] for o in results["A"]["other_episodes"]] == [False]
