"""The boundary of the ROS protocol without ROS: what each side accepts, the fleet key's
signatures, the step gate, the digests.  Needs no ROS install: the message stand-ins
are plain objects with the fields of the .msg files (checked against those files)."""

import math
import re
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from gatgs_ros.ros import protocol
from gatgs_ros.ros.protocol import FleetKey, FleetKeyError, StepGate

MSG_DEFS = Path(__file__).resolve().parent.parent / "msg_defs"
KINDS = {"sense": ("msg/RobotSense.msg", 0), "action": ("msg/RobotAction.msg", 0),
         "status": ("msg/EpisodeStatus.msg", 0), "request": ("srv/GetFeatures.srv", 0),
         "reply": ("srv/GetFeatures.srv", 1), "embedding": ("msg/Embedding.msg", 0),
         "negotiation": ("msg/Negotiation.msg", 0)}


def _fields_of(path: str, part: int):
    """Return the field names of a .msg file (or of a .srv's request/response part)."""
    text = (MSG_DEFS / path).read_text().split("\n---\n")[part]
    names = []
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        if line and "=" not in line:
            names.append(line.split()[1])
    return names


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_the_signed_fields_are_every_field_of_the_message(kind):
    """Check WIRE_FIELDS lists every field of each message, in order, but the signature."""
    names = _fields_of(*KINDS[kind])
    assert names[-1] == "signature" and "episode_id" in names
    assert [name for name, _ in protocol.WIRE_FIELDS[kind]] == names[:-1]


def _sense(**fields):
    base = dict(episode_id="ep", step=3, robot_id=1, row=2, col=2, goal_row=4, goal_col=0,
                fov_height=3, fov_width=3,
                fov_obstacles=[0] * 9, visible_ids=[0], visible_drow=[-1], visible_dcol=[1],
                parked_rows=[4], parked_cols=[0], deadline_s=1.0, final=False, signature=b"")
    return SimpleNamespace(**{**base, **fields})


def _action(**fields):
    base = dict(episode_id="ep", step=3, robot_id=1, action=4, preferences=[4, 0, 1, 2, 3],
                mode=0, received_from=[0], requests_sent=1, requests_failed=0,
                requests_timed_out=0, served_to=[2], decide_s=0.01, instance_id="abc",
                rejected=0, signature=b"")
    return SimpleNamespace(**{**base, **fields})


def _status(**fields):
    base = dict(episode_id="ep", case_digest="c", map_digest="m", started_s=1.5,
                fov_height=7, fov_width=7, arbitration="central", swap=True, hindrance=True,
                state=1, step=0, time_limit=10, num_agents=3,
                agents_at_goal=0, message="step 0", signature=b"")
    return SimpleNamespace(**{**base, **fields})


def _negotiation(**fields):
    base = dict(episode_id="ep", step=3, sender=1, kind=protocol.RESERVE, receivers=[0, 2],
                cluster=0, seq=4, row=2, col=3, goal_row=0, goal_col=0, waiting=0, base=0,
                ok=False, origin=0, view=0, signature=b"")
    return SimpleNamespace(**{**base, **fields})


@pytest.mark.parametrize("fields, reason", [
    ({}, None),
    ({"kind": protocol.HELLO, "goal_row": 4, "goal_col": 4}, None),
    ({"kind": 9}, "bad_negotiation"),
    ({"sender": 3}, "bad_negotiation"),             # not in the case
    ({"receivers": [0, 5]}, "bad_negotiation"),
    ({"origin": 9}, "bad_negotiation"),
    ({"row": 5}, "bad_negotiation"),                # the cell off the 5x5 map
    ({"kind": protocol.HELLO, "goal_col": -1}, "bad_negotiation"),
    ({"kind": protocol.TURN, "row": 9}, None),      # a turn names no cell
])
def test_a_negotiation_message_is_checked(fields, reason):
    """Check a robot's negotiation check: kind, robot ids, cells."""
    assert protocol.check_negotiation(_negotiation(**fields), 3, (5, 5)) == reason


def _reply(**fields):
    base = dict(episode_id="ep", ok=True, step=3, robot_id=2, requester_id=1,
                exchange_round=0, features=[0.5, -1.0], message="", signature=b"")
    return SimpleNamespace(**{**base, **fields})


@pytest.mark.parametrize("fields, reason", [
    ({}, None),
    ({"robot_id": 0}, "wrong_robot"),
    ({"row": -1}, "bad_position"),
    ({"col": 5}, "bad_position"),
    ({"goal_row": 5}, "bad_position"),
    ({"goal_col": -1}, "bad_position"),
    ({"fov_height": 5}, "bad_fov"),
    ({"fov_obstacles": [0] * 8}, "bad_fov"),
    ({"fov_obstacles": [0] * 8 + [7]}, "bad_fov"),
    ({"visible_drow": []}, "bad_neighbours"),
    ({"visible_ids": [1]}, "bad_neighbours"),             # itself
    ({"visible_ids": [3]}, "bad_neighbours"),             # not in the case
    ({"visible_ids": [0, 0], "visible_drow": [1, -1], "visible_dcol": [0, 0]},
     "bad_neighbours"),
    ({"visible_drow": [2]}, "bad_neighbours"),            # outside the 3x3 FOV
    ({"visible_drow": [0], "visible_dcol": [0]}, "bad_neighbours"),
    ({"parked_rows": [4, 1]}, "bad_position"),
    ({"parked_cols": [5]}, "bad_position"),
    ({"deadline_s": math.nan}, "bad_value"),
    ({"deadline_s": 0.0}, "bad_value"),
])
def test_a_sense_is_checked_field_by_field(fields, reason):
    """Check a robot's sense check names each malformed field's reason."""
    assert protocol.check_sense(_sense(**fields), 1, (3, 3), (5, 5), 3) == reason


@pytest.mark.parametrize("fields, reason", [
    ({}, None),
    ({"robot_id": 3}, "bad_reply"),
    ({"requester_id": 0}, "bad_reply"),       # an answer to another robot's request
    ({"step": 2}, "bad_reply"),
    ({"exchange_round": 1}, "bad_reply"),     # an answer of another round
    ({"features": [0.5]}, "bad_reply"),
    ({"features": [0.5, math.nan]}, "bad_reply"),
    ({"ok": False, "features": []}, None),    # a refusal of this request is an answer
])
def test_a_reply_must_answer_the_request(fields, reason):
    """Check a feature reply is taken only as the answer to its own request."""
    assert protocol.check_reply(_reply(**fields), 2, 1, 3, 0, 2) == reason


@pytest.mark.parametrize("fields, reason", [
    ({}, None),
    ({"robot_id": 4}, "bad_embedding"),         # another robot's value on this topic
    ({"step": 2}, "bad_embedding"),             # a past step's
    ({"exchange_round": 1}, "bad_embedding"),   # another round's
    ({"features": [0.5]}, "bad_embedding"),     # not the embedding's width
    ({"features": [0.5, float("nan")]}, "bad_embedding"),
])
def test_an_embedding_is_taken_only_as_the_value_asked_for(fields, reason):
    """Check a topic sample is used only if it is robot 2's value of step 3, round 0."""
    msg = SimpleNamespace(**{"episode_id": "ep", "step": 3, "robot_id": 2,
                             "exchange_round": 0, "features": [0.5, -1.0], **fields})
    assert protocol.check_embedding(msg, 2, 3, 0, 2) == reason


@pytest.mark.parametrize("fields, reason", [
    ({}, None),
    ({"requester_id": 1}, "bad_request"),     # the server itself
    ({"requester_id": 9}, "bad_request"),     # no robot of the case
    ({"exchange_round": 3}, "bad_request"),   # a round the variant does not have
])
def test_a_request_is_checked(fields, reason):
    """Check a feature request names another robot of the case and an existing round."""
    request = SimpleNamespace(**{"episode_id": "ep", "step": 3, "requester_id": 0,
                                 "exchange_round": 0, **fields})
    assert protocol.check_request(request, 1, 3, 3) == reason


@pytest.mark.parametrize("fields, bad", [
    ({}, False), ({"episode_id": ""}, True), ({"episode_id": "a b"}, True),
    ({"state": 7}, True), ({"agents_at_goal": 4}, True), ({"started_s": math.inf}, True),
    ({"arbitration": "vote"}, True), ({"arbitration": "negotiated"}, False),
])
def test_a_status_is_checked(fields, bad):
    """Check a malformed status (no episode id, an unknown state, counts) is refused."""
    assert (protocol.check_status(_status(**fields)) == "bad_status") == bad


def test_a_signature_covers_every_field_and_the_episode():
    """Check signing: a good signature passes, any change of any field fails, none is unsigned.

    A message of another kind with the same values, or signed with another key,
    fails too.
    """
    key = FleetKey(b"k" * 32)
    samples = {"sense": _sense(), "action": _action(), "status": _status(),
               "reply": _reply(),
               "request": SimpleNamespace(episode_id="ep", step=3, requester_id=0,
                                          exchange_round=0, signature=b""),
               "embedding": SimpleNamespace(episode_id="ep", step=3, robot_id=2,
                                            exchange_round=0, features=[0.5, -1.0],
                                            signature=b""),
               "negotiation": _negotiation()}
    changed = {"str": "other", "int": 77, "f64": 2.5, "f32": 0.25, "ints": [1, 2, 3],
               "f32s": [9.0]}
    for kind, msg in samples.items():
        protocol.sign_message(msg, kind, key)
        assert len(msg.signature) == protocol.SIGNATURE_BYTES
        assert key.check(kind, msg, msg.signature) is None
        assert key.check(kind, msg, b"") == "unsigned"
        assert FleetKey(b"q" * 32).check(kind, msg, msg.signature) == "bad_signature"
        assert key.check(kind, msg, msg.signature[:-1]) == "bad_signature"
        for name, how in protocol.WIRE_FIELDS[kind]:
            original = getattr(msg, name)
            setattr(msg, name, changed[how])
            assert key.check(kind, msg, msg.signature) == "bad_signature", (kind, name)
            setattr(msg, name, original)
    action = _action()
    protocol.sign_message(action, "action", key)
    assert key.check("sense", _sense(), action.signature) == "bad_signature"


def test_the_encoding_tells_fields_apart():
    """Check length prefixes: moving a character from one string field to the next differs."""
    a = _reply(episode_id="ab", message="c")
    b = _reply(episode_id="a", message="bc")
    assert protocol.canonical("reply", a) != protocol.canonical("reply", b)
    # Float32 fields sign what the wire carries: a double is rounded to float32 first.
    assert protocol.canonical("action", _action(decide_s=0.1)) == \
        protocol.canonical("action", _action(decide_s=float(np.float32(0.1))))
    # A mapping of the fields encodes like the message.
    fields = vars(_status())
    assert protocol.canonical("status", fields) == protocol.canonical("status", _status())


def test_key_files(tmp_path):
    """Check a key file is read (whitespace stripped) and a short or missing one refused."""
    good = tmp_path / "key"
    good.write_bytes(b"0123456789abcdef0123\n")
    key = protocol.load_fleet_key(str(good))
    assert key.sign("request", {"episode_id": "e", "step": 1, "requester_id": 0,
                                "exchange_round": 0}) == \
        FleetKey(b"0123456789abcdef0123").sign(
            "request", {"episode_id": "e", "step": 1, "requester_id": 0, "exchange_round": 0})
    assert protocol.load_fleet_key("") is None
    short = tmp_path / "short"
    short.write_bytes(b"tiny\n")
    with pytest.raises(FleetKeyError, match="at least 16 bytes"):
        protocol.load_fleet_key(str(short))
    with pytest.raises(FleetKeyError, match="cannot read"):
        protocol.load_fleet_key(str(tmp_path / "missing"))


def test_the_step_gate_acts_on_the_next_step_and_holds_a_jump():
    """Check made-up future steps are held, the real next step still acted on.

    The probe: a spoofed future RobotSense made the robot skip the real step.  A
    spoofer following the real senses sends one three steps ahead after each; its
    spoofs may even reach the robot before the real sense they copy.
    """
    gate = StepGate()
    gate.witness(0)
    assert gate.admit(0) == "act"
    gate.enter(0)
    assert gate.admit(3, "spoof of 0") == "held"
    assert gate.witness(1) is None                   # the status of step 1: in step
    assert gate.admit(4, "spoof of 1") == "held"     # came before the real sense of 1
    assert gate.admit(1, "real 1") == "act"          # the real step is not skipped
    gate.enter(1)
    assert gate.admit(1) == "stale" and gate.admit(0) == "stale"
    assert gate.witness(2) is None and gate.admit(2) == "act"
    gate.enter(2)
    # The status of step 3 before the real sense of 3: the held spoof of 3 is not due,
    # as the robot is in step; the real sense of 3 is acted on when it comes.
    assert gate.witness(3) is None
    assert gate.admit(3, "real 3") == "act"


def test_a_robot_that_fell_behind_rejoins_at_the_announced_step():
    """Check a jump is taken once the status announces the step: cut off, or restarted."""
    gate = StepGate()
    for step in range(3):
        gate.witness(step)
        assert gate.admit(step) == "act"
        gate.enter(step)
    assert gate.admit(9, "real 9") == "held"         # steps 3..8 were lost
    assert gate.admit(60, "spoof") == "held"
    assert gate.witness(9) == "real 9"               # the simulator is at 9: act on it
    assert gate.admit(9) == "act"
    gate.enter(9)
    assert gate.witness(10) is None                  # 60 is not reached
    assert gate.admit(10) == "act"
    fresh = StepGate()                               # a restart while the episode runs
    assert fresh.admit(37, "s37") == "held"
    assert fresh.witness(37) == "s37"
    fresh = StepGate()
    fresh.witness(37)                                # the latched status came first
    assert fresh.admit(37) == "act" and fresh.admit(90) == "held"


def test_the_step_gate_keeps_the_nearest_held_steps():
    """Check a flood of far-future steps cannot push out a near one, and the latest wins."""
    gate = StepGate(keep=4)
    assert gate.admit(5, "first 5") == "held"
    for step in range(100, 120):
        assert gate.admit(step, "far") == "held"
    assert gate.admit(5, "second 5") == "held"
    assert gate.admit(6, "6") == "held"
    assert gate.witness(6) == "6"                    # the latest reached; 5 is dropped
    assert gate.witness(7) is None


def test_digests_and_ids():
    """Check the digests tell maps and cases apart and episode ids are well formed."""
    grid = np.zeros((4, 5), dtype=np.uint8)
    other = grid.copy()
    other[1, 1] = 1
    assert protocol.map_digest(grid) == protocol.map_digest(grid.copy())
    assert protocol.map_digest(grid) != protocol.map_digest(other)
    assert protocol.map_digest(grid) != protocol.map_digest(grid.reshape(5, 4))
    starts, goals = [(0, 0), (1, 0)], [(3, 4), (2, 4)]
    assert protocol.case_digest(grid, starts, goals) != \
        protocol.case_digest(grid, starts, goals[::-1])
    ids = {protocol.new_episode_id() for _ in range(20)}
    assert len(ids) == 20 and all(re.fullmatch(r"[0-9a-f]{16}", i) for i in ids)
    assert all(protocol.check_token(i, "episode id") is None for i in ids)


def test_occupancy_data_of_the_wrong_size_is_refused():
    """Check a map message whose data does not fill its size is one clear error."""
    msg = SimpleNamespace(info=SimpleNamespace(height=2, width=3), data=[0] * 5)
    with pytest.raises(ValueError, match="no 2x3 map"):
        protocol.occupancy_to_grid(msg)
