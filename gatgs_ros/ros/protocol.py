"""What crosses the wire between ``grid_sim`` and the agents, and what each side accepts.

One place decides what crosses the wire, so the simulator and every robot agree:

* ``/map`` (``nav_msgs/OccupancyGrid``, reliable + transient-local): the static map,
  sent once; a robot that starts late still gets it.  ROS grids grow upward from
  the origin while our cells are ``(row, col)`` with row 0 at the top, so map row
  ``r`` is grid row ``height - 1 - r`` (RViz shows the map the right way up);
  :func:`grid_to_occupancy` and :func:`occupancy_to_grid` are exact inverses.
  ``/episode_status`` names the map's digest, so a robot takes only its episode's map.
* ``/robot_<id>/sense`` and ``/robot_<id>/action`` (reliable, keep-last): the
  lock-step protocol; ``/robot_<id>/get_features``: the feature service.
* ``/episode_status`` (reliable + transient-local), ``/clock``, ``/markers``.

**The boundary.**  Every incoming message is checked here before anything acts on
it (:func:`check_action`, :func:`check_sense`, :func:`check_request`,
:func:`check_reply`, :func:`check_status`): each returns ``None`` or the reason it
is rejected, which the receiver counts.  Every sense, status, action, feature
request and reply carries the **episode id** grid_sim chose, and with a **fleet key**
(:class:`FleetKey`) an HMAC-SHA256 over its fields (:data:`WIRE_FIELDS`, the
episode id among them).  :class:`StepGate` decides which sense a robot acts on.

This module imports no ROS package at load time (the QoS helpers import rclpy when
called), so :class:`~gatgs_ros.ros.episode.EpisodeBook` and the checks are tested
without ROS.
"""

from __future__ import annotations

import hashlib
import hmac
import math
import re
import secrets
import struct
from pathlib import Path
from typing import Any, Dict, Iterable, List, Mapping, Optional, Sequence, Tuple

import numpy as np

from gatgs_ros.core.arbiter import ARBITRATIONS
from gatgs_ros.core.grid import NUM_ACTIONS
from gatgs_ros.core.preferences import check_preferences

MAP_TOPIC = "/map"
STATUS_TOPIC = "/episode_status"
CLOCK_TOPIC = "/clock"
MARKERS_TOPIC = "/markers"
NEGOTIATION_TOPIC = "/negotiation"
FRAME_ID = "map"
OCCUPIED, FREE = 100, 0

# Every message kind of the protocol, in the order results list them.
MESSAGE_KINDS = ("map", "sense", "action", "feature_request", "feature_reply",
                 "episode_status", "clock", "markers")

# RobotAction.MODE_* and EpisodeStatus.STATE_*, as the .msg files define them.
MODE_LEARNED, MODE_EXPERT, MODE_RULE = 0, 1, 2
STATE_WAITING, STATE_RUNNING, STATE_SUCCESS, STATE_FAILED = 0, 1, 2, 3
TERMINAL_STATES = (STATE_SUCCESS, STATE_FAILED)

SIGNATURE_BYTES = 32  # HMAC-SHA256
MIN_KEY_BYTES = 16
_TOKEN = re.compile(r"^[A-Za-z0-9_.-]{1,64}$")


def robot_namespace(robot_id: int) -> str:
    """Return the namespace of robot ``robot_id``'s node and topics."""
    return f"/robot_{int(robot_id)}"


def sense_topic(robot_id: int) -> str:
    """Return the topic where ``grid_sim`` tells the robot what its sensor sees."""
    return f"{robot_namespace(robot_id)}/sense"


def navigate_action(robot_id: int) -> str:
    """Return the name of the action that sends the robot to a cell (grid_sim's serve mode)."""
    return f"{robot_namespace(robot_id)}/navigate"


def action_topic(robot_id: int) -> str:
    """Return the topic where the robot publishes its action."""
    return f"{robot_namespace(robot_id)}/action"


def features_service(robot_id: int) -> str:
    """Return the name of the robot's feature service."""
    return f"{robot_namespace(robot_id)}/get_features"


def embedding_topic(robot_id: int) -> str:
    """Return the topic the robot publishes its asked-for embeddings on (topic transport)."""
    return f"{robot_namespace(robot_id)}/embedding"


# -- QoS and lean entities (rclpy imported on use) -------------------------------


def latched_qos(depth: int = 1):
    """Return a reliable, transient-local QoS: late joiners get the last message."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(depth=depth, history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


def step_qos(depth: int):
    """Return a reliable, volatile, keep-last QoS: the lock-step sense and action topics."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(depth=depth, history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


# Lean entities.  rclpy rebuilds its wait set from every entity of every node on
# each spin, so with many robots in a process its cost grows with their count:
# the default QoS-event handlers (two waitables per publisher and subscription,
# which only warn about incompatible QoS) and the type-description service of
# each node are left out.
def lean_node_overrides() -> list:
    """Return the parameter overrides of a lean node (no type-description service)."""
    from rclpy.parameter import Parameter

    return [Parameter("start_type_description_service", value=False)]


LEAN_NODE_OVERRIDE_NAMES = ("start_type_description_service",)


def lean_sub():
    """Return subscription event callbacks without rclpy's default handlers."""
    from rclpy.event_handler import SubscriptionEventCallbacks

    return SubscriptionEventCallbacks(use_default_callbacks=False)


def lean_pub():
    """Return publisher event callbacks without rclpy's default handlers."""
    from rclpy.event_handler import PublisherEventCallbacks

    return PublisherEventCallbacks(use_default_callbacks=False)


# -- the map -----------------------------------------------------------------------


def grid_to_occupancy(grid: np.ndarray, msg) -> None:
    """Fill ``nav_msgs/OccupancyGrid`` ``msg`` from a ``uint8`` 0/1 grid (1 cell = 1 m)."""
    grid = np.asarray(grid, dtype=np.uint8)
    height, width = grid.shape
    msg.header.frame_id = FRAME_ID
    msg.info.resolution = 1.0
    msg.info.width = int(width)
    msg.info.height = int(height)
    msg.info.origin.orientation.w = 1.0
    flipped = np.flipud(grid).astype(np.int8) * OCCUPIED
    msg.data = flipped.ravel().tolist()


def occupancy_to_grid(msg) -> np.ndarray:
    """Return the ``uint8`` 0/1 grid of an ``OccupancyGrid`` (unknown cells: obstacles).

    Raises ``ValueError`` when the data does not fill ``height x width``.
    """
    height, width = int(msg.info.height), int(msg.info.width)
    if height < 1 or width < 1 or len(msg.data) != height * width:
        raise ValueError(f"an OccupancyGrid of {len(msg.data)} cells is no "
                         f"{height}x{width} map")
    data = np.asarray(msg.data, dtype=np.int16).reshape(height, width)
    return np.flipud(data != FREE).astype(np.uint8).copy()


def map_digest(grid: np.ndarray) -> str:
    """Return a short digest of a 0/1 grid: which map an episode runs on."""
    grid = np.ascontiguousarray(grid, dtype=np.uint8)
    data = struct.pack("<II", *grid.shape) + grid.tobytes()
    return hashlib.sha256(data).hexdigest()[:16]


def case_digest(grid: np.ndarray, starts: Sequence, goals: Sequence) -> str:
    """Return a short digest of a case (map, starts, goals): agents bind to its episode."""
    cells = np.asarray([list(starts), list(goals)], dtype="<i8").tobytes()
    return hashlib.sha256(map_digest(grid).encode() + cells).hexdigest()[:16]


def cell_to_xy(cell: Sequence[int], height: int) -> Tuple[float, float]:
    """Return the map-frame centre ``(x, y)`` in metres of grid cell ``(row, col)``."""
    return float(cell[1]) + 0.5, float(height - 1 - cell[0]) + 0.5


# -- episode ids and the fleet key -------------------------------------------------


def new_episode_id() -> str:
    """Return a fresh random episode id (16 hex digits)."""
    return secrets.token_hex(8)


def check_token(value: str, what: str) -> Optional[str]:
    """Return why ``value`` is no episode or instance id (1-64 of ``A-Za-z0-9_.-``)."""
    if not isinstance(value, str) or not _TOKEN.match(value):
        return f"{what} must be 1 to 64 characters of A-Z a-z 0-9 _ . -, not {value!r:.80}"
    return None


# The signed fields of each message kind, in wire order, with how each is encoded;
# ``signature`` itself is left out.  test_ros_protocol checks them against the .msg
# and .srv files, so the two cannot drift apart.
WIRE_FIELDS: Dict[str, Tuple[Tuple[str, str], ...]] = {
    "sense": (("episode_id", "str"), ("step", "int"), ("robot_id", "int"), ("row", "int"),
              ("col", "int"), ("goal_row", "int"), ("goal_col", "int"), ("fov_height", "int"),
              ("fov_width", "int"),
              ("fov_obstacles", "ints"), ("visible_ids", "ints"), ("visible_drow", "ints"),
              ("visible_dcol", "ints"), ("parked_rows", "ints"), ("parked_cols", "ints"),
              ("deadline_s", "f64"), ("final", "int")),
    "action": (("episode_id", "str"), ("step", "int"), ("robot_id", "int"),
               ("action", "int"), ("preferences", "ints"), ("mode", "int"),
               ("received_from", "ints"), ("requests_sent", "int"),
               ("requests_failed", "int"), ("requests_timed_out", "int"),
               ("served_to", "ints"), ("decide_s", "f32"), ("instance_id", "str"),
               ("rejected", "int")),
    "request": (("episode_id", "str"), ("step", "int"), ("requester_id", "int"),
                ("exchange_round", "int")),
    "reply": (("episode_id", "str"), ("ok", "int"), ("step", "int"), ("robot_id", "int"),
              ("requester_id", "int"), ("exchange_round", "int"), ("features", "f32s"),
              ("message", "str")),
    "embedding": (("episode_id", "str"), ("step", "int"), ("robot_id", "int"),
                  ("exchange_round", "int"), ("features", "f32s")),
    "status": (("episode_id", "str"), ("case_digest", "str"), ("map_digest", "str"),
               ("started_s", "f64"), ("fov_height", "int"), ("fov_width", "int"),
               ("arbitration", "str"), ("swap", "int"), ("hindrance", "int"),
               ("state", "int"), ("step", "int"),
               ("time_limit", "int"), ("num_agents", "int"), ("agents_at_goal", "int"),
               ("message", "str")),
    "negotiation": (("episode_id", "str"), ("step", "int"), ("sender", "int"), ("kind", "int"),
                    ("receivers", "ints"), ("cluster", "int"), ("seq", "int"), ("row", "int"),
                    ("col", "int"), ("goal_row", "int"), ("goal_col", "int"),
                    ("waiting", "int"), ("base", "int"), ("ok", "int"), ("origin", "int"),
                    ("view", "int")),
}


def canonical(kind: str, values: Any) -> bytes:
    """Return the bytes a signature covers: the kind and every field of ``WIRE_FIELDS``.

    ``values`` is the message itself or a mapping of its fields.  Each field is
    length-prefixed or of fixed width, so no two messages encode alike.
    """
    get = values.__getitem__ if isinstance(values, Mapping) else values.__getattribute__
    parts = [kind.encode(), b"\0"]
    for name, how in WIRE_FIELDS[kind]:
        value = get(name)
        if how == "int":
            parts.append(struct.pack("<q", int(value)))
        elif how == "str":
            raw = str(value).encode("utf-8", "surrogatepass")
            parts += [struct.pack("<I", len(raw)), raw]
        elif how == "ints":
            if isinstance(value, (bytes, bytearray)):
                value = memoryview(value)
            raw = np.asarray(value, dtype="<i8").tobytes()
            parts += [struct.pack("<I", len(raw)), raw]
        elif how == "f32s":
            raw = np.asarray(value, dtype="<f4").tobytes()
            parts += [struct.pack("<I", len(raw)), raw]
        elif how == "f32":
            parts.append(np.float32(value).tobytes())
        else:  # f64
            parts.append(struct.pack("<d", float(value)))
    return b"".join(parts)


class FleetKeyError(ValueError):
    """The fleet key file cannot be used (one clear line)."""


class FleetKey:
    """A shared secret of the fleet: signs and checks messages with HMAC-SHA256.

    It proves a message came from a holder of the key and was not altered; it does
    not hide it (anyone on the network can read it) nor stop a holder's message of
    the current step from being sent again (the receivers' step rules catch a
    replay of any other step).
    """

    def __init__(self, secret: bytes):
        if len(secret) < MIN_KEY_BYTES:
            raise FleetKeyError(f"a fleet key needs at least {MIN_KEY_BYTES} bytes, "
                                f"got {len(secret)}")
        self._secret = bytes(secret)

    @classmethod
    def from_file(cls, path) -> "FleetKey":
        """Read a key file (its bytes, surrounding whitespace stripped)."""
        try:
            secret = Path(path).read_bytes().strip()
        except OSError as err:
            raise FleetKeyError(f"cannot read the fleet key file {path}: "
                                f"{err.strerror or err}") from None
        try:
            return cls(secret)
        except FleetKeyError as err:
            raise FleetKeyError(f"fleet key file {path}: {err}") from None

    def sign(self, kind: str, values: Any) -> bytes:
        """Return the signature of a message of ``kind``."""
        return hmac.new(self._secret, canonical(kind, values), hashlib.sha256).digest()

    def check(self, kind: str, values: Any, signature) -> Optional[str]:
        """Return ``None`` for a good signature, else ``unsigned`` or ``bad_signature``."""
        got = bytes(signature)
        if not got:
            return "unsigned"
        if len(got) != SIGNATURE_BYTES \
                or not hmac.compare_digest(got, self.sign(kind, values)):
            return "bad_signature"
        return None


def load_fleet_key(path: str) -> Optional[FleetKey]:
    """Return the fleet key of a ``fleet_key_file`` parameter (``""``: none)."""
    return FleetKey.from_file(path) if path else None


def sign_message(msg, kind: str, key: Optional[FleetKey]) -> None:
    """Set ``msg.signature`` (left empty without a key)."""
    msg.signature = key.sign(kind, msg) if key is not None else b""


# -- what each side accepts ---------------------------------------------------------


def _finite(x) -> bool:
    return isinstance(x, (int, float)) and math.isfinite(x)


def _ids_ok(ids: Iterable[int], num_robots: Optional[int], own: int) -> bool:
    return all(int(j) != own and (num_robots is None or int(j) < num_robots) for j in ids)


def check_action(msg: Mapping, num_robots: int, max_requests: int) -> Optional[str]:
    """Return why an action (an :func:`action_summary`) is malformed, or ``None``.

    Reasons: ``bad_action`` (an action outside 0..4 or ``preferences`` that are no
    order of the five), ``bad_mode``, ``bad_ids`` (a peer in ``received_from`` or
    ``served_to`` that is no other robot of the case), ``bad_counters`` (counts that
    contradict each other: more timed-out than failed requests, more replies and
    refusals than requests sent, or more than ``max_requests``), ``bad_value``
    (``decide_s`` not a finite number >= 0), ``bad_instance``.
    """
    rid = int(msg["robot_id"])
    order = msg["preferences"]
    if not 0 <= int(msg["action"]) < NUM_ACTIONS or \
            (len(order) and check_preferences(order) is not None):
        return "bad_action"
    if int(msg["mode"]) not in (MODE_LEARNED, MODE_EXPERT, MODE_RULE):
        return "bad_mode"
    if not (_ids_ok(msg["received_from"], num_robots, rid)
            and _ids_ok(msg["served_to"], num_robots, rid)):
        return "bad_ids"
    sent, failed = int(msg["requests_sent"]), int(msg["requests_failed"])
    timed_out, received = int(msg["requests_timed_out"]), len(msg["received_from"])
    if timed_out > failed or received + failed - timed_out > sent \
            or max(sent, failed, received, len(msg["served_to"])) > max_requests:
        return "bad_counters"
    if not (_finite(msg["decide_s"]) and msg["decide_s"] >= 0):
        return "bad_value"
    if check_token(msg["instance_id"], "instance id") is not None:
        return "bad_instance"
    return None


def check_sense(msg, robot_id: int, fov: Tuple[int, int], map_shape: Tuple[int, int],
                num_robots: Optional[int] = None) -> Optional[str]:
    """Return why a ``RobotSense`` cannot be robot ``robot_id``'s reading, or ``None``.

    Reasons: ``wrong_robot``, ``bad_position`` (the robot or its goal off the map),
    ``bad_fov`` (not the
    model's FOV, or a window that is not ``fov_height x fov_width`` zeros and ones),
    ``bad_neighbours`` (lists of unequal length, repeated ids, the robot itself, an
    id not in the case or an offset outside the FOV), ``bad_value`` (``deadline_s``
    not a finite number > 0).
    """
    if int(msg.robot_id) != robot_id:
        return "wrong_robot"
    if not (0 <= msg.row < map_shape[0] and 0 <= msg.col < map_shape[1]
            and 0 <= msg.goal_row < map_shape[0] and 0 <= msg.goal_col < map_shape[1]):
        return "bad_position"
    fh, fw = int(fov[0]), int(fov[1])
    if (msg.fov_height, msg.fov_width) != (fh, fw) or len(msg.fov_obstacles) != fh * fw \
            or max(msg.fov_obstacles, default=0) > 1:
        return "bad_fov"
    ids, drow, dcol = msg.visible_ids, msg.visible_drow, msg.visible_dcol
    if not len(ids) == len(drow) == len(dcol) or len(set(ids)) != len(ids) \
            or not _ids_ok(ids, num_robots, robot_id) \
            or any(abs(r) > fh // 2 or abs(c) > fw // 2 or r == c == 0
                   for r, c in zip(drow, dcol)):
        return "bad_neighbours"
    if len(msg.parked_rows) != len(msg.parked_cols) \
            or not all(0 <= r < map_shape[0] and 0 <= c < map_shape[1]
                       for r, c in zip(msg.parked_rows, msg.parked_cols)):
        return "bad_position"
    if not (_finite(msg.deadline_s) and msg.deadline_s > 0):
        return "bad_value"
    return None


def check_request(request, robot_id: int, rounds: int,
                  num_robots: Optional[int] = None) -> Optional[str]:
    """Return why a feature request to robot ``robot_id`` is malformed, or ``None``."""
    if not _ids_ok([request.requester_id], num_robots, robot_id) \
            or not 0 <= request.exchange_round < rounds:
        return "bad_request"
    return None


def check_reply(reply, peer: int, requester: int, step: int, round_: int,
                width: int) -> Optional[str]:
    """Return why a feature reply is not ``peer``'s answer to this request, or ``None``.

    A refusal (``ok=false``) is a good reply as long as it answers this request; an
    answer carries exactly ``width`` finite features.
    """
    if (int(reply.robot_id), int(reply.requester_id), int(reply.step),
            int(reply.exchange_round)) != (peer, requester, step, round_):
        return "bad_reply"
    if reply.ok and (len(reply.features) != width
                     or not np.isfinite(np.asarray(reply.features, dtype=np.float64)).all()):
        return "bad_reply"
    return None


def check_embedding(msg, peer: int, step: int, round_: int, width: int) -> Optional[str]:
    """Return why an ``Embedding`` is not ``peer``'s value of this step and round, or ``None``.

    A robot publishes one per step and round asked of it; the asker takes the one
    its request named (reason ``bad_embedding`` otherwise).
    """
    if (int(msg.robot_id), int(msg.step), int(msg.exchange_round)) != (peer, step, round_) \
            or len(msg.features) != width \
            or not np.isfinite(np.asarray(msg.features, dtype=np.float64)).all():
        return "bad_embedding"
    return None


def check_status(msg) -> Optional[str]:
    """Return why an ``EpisodeStatus`` is malformed, or ``None`` (reason ``bad_status``)."""
    if check_token(msg.episode_id, "episode id") is not None \
            or msg.state not in (STATE_WAITING, STATE_RUNNING) + TERMINAL_STATES \
            or msg.agents_at_goal > msg.num_agents or not _finite(msg.started_s) \
            or msg.arbitration not in ARBITRATIONS:
        return "bad_status"
    return None


# Negotiation.KIND_*, as gatgs_ros.core.negotiation.KINDS names them.
HELLO, TURN, REQUEST, REPLY, RESERVE, PULL, PROBE, LEFT, VIEW = range(9)
NEGOTIATION_KINDS = ("hello", "turn", "request", "reply", "reserve", "pull", "probe", "left",
                     "view")


def check_negotiation(msg, num_robots: int, map_shape: Tuple[int, int]) -> Optional[str]:
    """Return why a ``Negotiation`` message is malformed, or ``None`` (``bad_negotiation``).

    Checked: the kind, every robot id in the case, its cells on the map.
    """
    cells = [(msg.row, msg.col)] if msg.kind in (HELLO, REQUEST, RESERVE, PULL) else []
    if msg.kind == HELLO:
        cells.append((msg.goal_row, msg.goal_col))
    if not 0 <= msg.kind < len(NEGOTIATION_KINDS) \
            or not all(0 <= int(i) < num_robots for i in (msg.sender, msg.origin,
                                                          *msg.receivers)) \
            or not all(0 <= r < map_shape[0] and 0 <= c < map_shape[1] for r, c in cells):
        return "bad_negotiation"
    return None


class StepGate:
    """Which sense a robot acts on: the next step at once, a jump only once announced.

    Lock-step senses come one step at a time: a robot acts at once on the step
    after the last one it entered.  A sense further ahead (the robot was cut off,
    restarted mid-episode, or someone sent a made-up future step) is held until
    the episode's status (:meth:`witness`, grid_sim's ``/episode_status``, sent
    at the start of every step) says the simulator has gone past the robot's next
    step (the robot fell behind) and reached the held one; then the robot acts on
    the latest held sense of a step reached.  A robot in step announces its own
    next step and so takes no jump at all.  Made-up future
    senses therefore never make a robot skip its real next step, however many
    come and in whatever order they arrive; a robot that really fell behind
    rejoins as soon as the status of the step arrives.  What it cannot tell apart
    without a fleet key: a made-up sense of the *next* step, or a made-up status.
    At most ``keep`` held steps are kept (the nearest ones).
    """

    def __init__(self, keep: int = 16):
        self.last = -1
        self.announced = -1
        self._held: Dict[int, Any] = {}
        self._keep = int(keep)

    def admit(self, step: int, payload: Any = None) -> str:
        """Return ``"act"``, ``"held"`` (a jump ahead, ``payload`` kept) or ``"stale"``."""
        step = int(step)
        if step <= self.last:
            return "stale"
        if step == self.last + 1 or step <= self.announced:
            return "act"
        self._held[step] = payload  # a later sense of the same step replaces it
        for far in sorted(self._held)[self._keep:]:
            del self._held[far]
        return "held"

    def witness(self, step: int) -> Any:
        """Take the simulator's announced step; return the held payload now due, or ``None``.

        Only a robot that fell behind (the announced step is past its next one)
        has one due: the latest held step the simulator has reached; the held
        steps before it are dropped.
        """
        self.announced = max(self.announced, int(step))
        due = [s for s in self._held if s <= self.announced]
        if not due or self.announced <= self.last + 1:
            return None
        payload = self._held[max(due)]
        for s in due:
            del self._held[s]
        return payload

    def enter(self, step: int) -> None:
        """Record that the robot acts on ``step`` now; held steps up to it are dropped."""
        self.last = int(step)
        self._held = {s: p for s, p in self._held.items() if s > self.last}


# -- message contents ----------------------------------------------------------------


def fill_sense(msg, step: int, robot_id: int, cell, goal, fov_window: np.ndarray,
               neighbours: Sequence[Tuple[int, int, int]], deadline_s: float,
               final: bool = False, parked: Sequence[Tuple[int, int]] = ()) -> None:
    """Fill a ``RobotSense`` from one robot's sensor reading and its current goal."""
    msg.step = int(step)
    msg.robot_id = int(robot_id)
    msg.row, msg.col = int(cell[0]), int(cell[1])
    msg.goal_row, msg.goal_col = int(goal[0]), int(goal[1])
    msg.fov_height, msg.fov_width = (int(s) for s in fov_window.shape)
    msg.fov_obstacles = np.asarray(fov_window, dtype=np.uint8).ravel().tobytes()
    msg.visible_ids = [int(n[0]) for n in neighbours]
    msg.visible_drow = [int(n[1]) for n in neighbours]
    msg.visible_dcol = [int(n[2]) for n in neighbours]
    msg.parked_rows = [int(c[0]) for c in parked]
    msg.parked_cols = [int(c[1]) for c in parked]
    msg.deadline_s = float(deadline_s)
    msg.final = bool(final)


def sense_window(msg) -> np.ndarray:
    """Return the FOV obstacle window a ``RobotSense`` carries, ``uint8 [h, w]``."""
    return np.frombuffer(bytes(msg.fov_obstacles), dtype=np.uint8).reshape(
        int(msg.fov_height), int(msg.fov_width))


def sense_neighbours(msg) -> List[Tuple[int, int, int]]:
    """Return the ``(id, drow, dcol)`` neighbours a ``RobotSense`` reports, ids ascending."""
    return sorted(zip((int(i) for i in msg.visible_ids), (int(r) for r in msg.visible_drow),
                      (int(c) for c in msg.visible_dcol)))


def action_summary(msg) -> Dict[str, object]:
    """Return a plain dict of a ``RobotAction``, for the checks, results and logs."""
    return {"episode_id": str(msg.episode_id), "step": int(msg.step),
            "robot_id": int(msg.robot_id), "action": int(msg.action),
            "preferences": [int(a) for a in msg.preferences], "mode": int(msg.mode),
            "received_from": [int(i) for i in msg.received_from],
            "requests_sent": int(msg.requests_sent),
            "requests_failed": int(msg.requests_failed),
            "requests_timed_out": int(msg.requests_timed_out),
            "served_to": [int(i) for i in msg.served_to], "decide_s": float(msg.decide_s),
            "instance_id": str(msg.instance_id), "rejected": int(msg.rejected)}
