"""Cost of the fleet key: signing and checking one step's messages of a 100-robot episode.

With ``fleet_key_file`` set, grid_sim signs every sense and its status and checks
every action; each robot checks its sense and the status, signs its action, and
signs and checks the feature requests and replies it sends and gets.  This builds
one step's real messages for a preset's case 0 (every robot at its start: its FOV
window, the robots it sees; actions with full preference orders; one feature
request and reply per visible neighbour, GAT-G's exchange, the most any variant
asks; 64 float32 features) and times :class:`gatgs_ros.ros.protocol.FleetKey` on
them, the median over ``--repeat`` rounds.

    python bench/fleet_key.py                       # 65x65_100, 200 rounds
    python bench/fleet_key.py --preset 50x50_100 --repeat 500

Output is Markdown, ready for the README.  Needs the ROS prefix (gatgs_msgs).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from gatgs_msgs.msg import EpisodeStatus, RobotAction, RobotSense  # noqa: E402
from gatgs_msgs.srv import GetFeatures  # noqa: E402

from gatgs_ros.presets import generate_cases  # noqa: E402
from gatgs_ros.policy.observation import ObstacleWindows, visible_neighbours  # noqa: E402
from gatgs_ros.ros import protocol  # noqa: E402

FOV = (7, 7)
FEATURES = 64


def step_messages(preset: str):
    """Return one step's messages of case 0 of ``preset``, by kind."""
    case = generate_cases(preset, 1, 0)[0]
    episode = protocol.new_episode_id()
    windows = ObstacleWindows(case.gmap, FOV)(*zip(*case.starts))
    seen = visible_neighbours(case.starts, FOV)
    senses, actions, requests, replies = [], [], [], []
    for i, cell in enumerate(case.starts):
        sense = RobotSense(episode_id=episode)
        protocol.fill_sense(sense, 7, i, cell, case.goals[i], windows[i], seen[i], 10.0)
        senses.append(sense)
        peers = [j for j, _, _ in seen[i]]
        actions.append(RobotAction(
            episode_id=episode, step=7, robot_id=i, action=1, preferences=[1, 4, 0, 2, 3],
            mode=0, received_from=peers, requests_sent=len(peers), served_to=peers,
            decide_s=0.0123, instance_id="0123456789ab", rejected=0))
        for j in peers:
            requests.append(GetFeatures.Request(episode_id=episode, step=7, requester_id=i,
                                                exchange_round=0))
            replies.append(GetFeatures.Response(
                episode_id=episode, ok=True, step=7, robot_id=j, requester_id=i,
                exchange_round=0, features=[0.25 * k for k in range(FEATURES)]))
    status = EpisodeStatus(episode_id=episode, case_digest="0" * 16, map_digest="1" * 16,
                           started_s=time.time(), fov_height=7, fov_width=7, state=1, step=7,
                           time_limit=300, num_agents=case.num_agents, message="step 7")
    return case.num_agents, {"sense": senses, "action": actions, "status": [status],
                             "request": requests, "reply": replies}


def _timed(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        began = time.perf_counter()
        fn()
        times.append(time.perf_counter() - began)
    return statistics.median(times)


def measure(messages: dict, repeat: int) -> dict:
    """Return, per kind, the median seconds to sign and to check all of its messages."""
    key = protocol.FleetKey(b"bench-key-0123456789abcdef")
    out = {}
    for kind, batch in messages.items():
        def sign(kind=kind, batch=batch):
            for msg in batch:
                protocol.sign_message(msg, kind, key)

        def check(kind=kind, batch=batch):
            for msg in batch:
                assert key.check(kind, msg, msg.signature) is None

        sign()
        out[kind] = {"n": len(batch), "sign_s": _timed(sign, repeat),
                     "check_s": _timed(check, repeat)}
    return out


def main(argv=None) -> int:
    """Print the per-step cost of the fleet key as a Markdown table."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--preset", default="65x65_100")
    parser.add_argument("--repeat", type=int, default=200)
    args = parser.parse_args(argv)
    if args.repeat < 1:
        parser.error("--repeat must be >= 1")
    robots, messages = step_messages(args.preset)
    cost = measure(messages, args.repeat)
    print(f"Fleet key cost per step, {args.preset} case 0 ({robots} robots), median of "
          f"{args.repeat} rounds\n")
    print("| message | per step | sign µs/msg | check µs/msg | sign + check ms/step |")
    print("|---|---|---|---|---|")
    total = 0.0
    for kind, c in cost.items():
        n = max(c["n"], 1)
        checks = robots if kind == "status" else 1  # every robot checks the status
        step_s = c["sign_s"] + checks * c["check_s"]
        total += step_s
        print(f"| {kind} | {c['n']} | {1e6 * c['sign_s'] / n:.1f} | "
              f"{1e6 * c['check_s'] / n:.1f} | {1e3 * step_s:.2f} |")
    sim_s = cost["sense"]["sign_s"] + cost["status"]["sign_s"] + cost["action"]["check_s"]
    print(f"| **all** | | | | **{1e3 * total:.2f}** |\n")
    print(f"grid_sim's own share (sign {robots} senses and the status, check {robots} "
          f"actions): {1e3 * sim_s:.2f} ms per step; the rest is spread over the robots "
          f"({1e3 * (total - sim_s) / robots:.3f} ms each).")
    return 0


if __name__ == "__main__":
    sys.exit(main())
