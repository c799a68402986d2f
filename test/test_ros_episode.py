"""grid_sim's bookkeeping without ROS: ownership, rejections, deadlines, cross-check,
and the preference orders it hands to the shield.  Needs no ROS install."""

import math

import pytest

from gatgs_ros.core.grid import DOWN, RIGHT, STAY
from gatgs_ros.core.shielding import apply_actions
from gatgs_ros.ros.episode import REJECT_REASONS, EpisodeBook


def _book(n=2, limit=10, seen=None):
    """A book on a free map; ``seen`` (a list) collects what each advance got."""
    starts = [(0, i * 2) for i in range(n)]
    goals = [(1, i * 2) for i in range(n)]

    def advance(pos, acts, prefs):
        if seen is not None:
            seen.append((list(acts), list(prefs)))
        return apply_actions(pos, acts)

    return EpisodeBook(starts, goals, limit, advance)


def _msg(robot, step, action=STAY, instance="a", received=(), served=(), sent=None,
         failed=0, timed_out=0, preferences=()):
    return {"episode_id": "ep", "step": step, "robot_id": robot, "action": action,
            "preferences": list(preferences), "mode": 0,
            "received_from": list(received), "requests_sent": len(received) + failed
            if sent is None else sent, "requests_failed": failed,
            "requests_timed_out": timed_out, "served_to": list(served), "decide_s": 0.0,
            "instance_id": instance}


def test_step_moves_and_success():
    """Check a step closes once every robot reported and moves them."""
    book = _book()
    assert book.waiting_for() == {0, 1} and not book.all_reported()
    assert book.offer(_msg(0, 0, DOWN, "a"), 0) == (True, "accepted")
    assert book.waiting_for() == {1} and not book.all_reported()
    assert book.offer(_msg(1, 0, DOWN, "b"), 1)[0]
    assert book.all_reported()
    book.close_step()
    assert book.positions == [(1, 0), (1, 2)] and book.success() and book.finished()
    assert book.messages["action"] == 2


@pytest.mark.parametrize("msg, topic, reason", [
    (_msg(5, 0), 0, "unknown_robot"),
    (_msg(1, 0), 0, "unknown_robot"),
    (_msg(0, 0), None, "unknown_robot"),
    (_msg(0, 1), 0, "future_step"),
])
def test_rejections(msg, topic, reason):
    """Check unknown ids, wrong topics and future steps are rejected by reason."""
    book = _book()
    assert book.offer(msg, topic) == (False, reason)
    assert book.rejections[reason] == 1 and book.rejection_samples[0]["reason"] == reason


def test_duplicate_stale_repeated():
    """Check a second instance, an old step and a repeat are rejected and counted."""
    book = _book()
    assert book.offer(_msg(0, 0, instance="a"), 0)[0]
    assert book.offer(_msg(0, 0, instance="b"), 0) == (False, "duplicate_id")
    assert book.offer(_msg(0, 0, instance="a"), 0) == (False, "repeated_step")
    book.offer(_msg(1, 0, instance="c"), 1)
    book.close_step()
    assert book.offer(_msg(0, 0, instance="a"), 0) == (False, "stale_step")
    assert book.offer(_msg(0, 0, instance="b"), 0) == (False, "stale_step")
    assert dict(book.rejections) == {**{reason: 0 for reason in REJECT_REASONS},
                                     "stale_step": 2, "duplicate_id": 1, "repeated_step": 1}


def test_preferences_reach_the_advance():
    """Check each robot's order reaches the shield; none sent, or no report, is None."""
    seen = []
    book = _book(3, seen=seen)
    assert book.offer(_msg(0, 0, DOWN, "a", preferences=[1, 4, 0, 2, 3]), 0)[0]
    assert book.offer(_msg(1, 0, DOWN, "b"), 1)[0]  # empty: only its own action
    book.close_step()  # robot 2 never reported: it stays, with no order
    assert seen == [([DOWN, DOWN, STAY], [(1, 4, 0, 2, 3), None, None])]
    assert book.offer(_msg(0, 1, STAY, "a", preferences=[4, 0, 1, 2, 3]), 0)[0]
    book.close_step()  # orders are per step: robot 0's step-0 order is gone for robot 1
    assert seen[1] == ([STAY, STAY, STAY], [(4, 0, 1, 2, 3), None, None])


@pytest.mark.parametrize("action, preferences", [
    (7, ()),                   # no action
    (DOWN, [1, 1, 0, 2, 3]),   # a repeat
    (DOWN, [1, 4, 0, 2]),      # too short
    (DOWN, [1, 4, 0, 2, 3, 0]),
    (DOWN, [1, 4, 0, 2, 9]),   # no action
])
def test_a_bad_action_or_order_is_rejected_and_the_robot_stays(action, preferences):
    """Check a malformed report is rejected as bad_action and counts as no report."""
    seen = []
    book = _book(2, seen=seen)
    assert book.offer(_msg(0, 0, action, "a", preferences=preferences), 0) \
        == (False, "bad_action")
    assert book.rejections["bad_action"] == 1
    assert book.rejection_samples[0]["reason"] == "bad_action"
    assert book.waiting_for() == {0, 1}  # robot 0 has not reported yet
    assert book.offer(_msg(1, 0, DOWN, "b", preferences=[1, 4, 0, 2, 3]), 1)[0]
    closed = book.close_step()  # the deadline: robot 0 misses the step and stays
    assert closed["missed"] == [0] and closed["actions"] == [STAY, DOWN]
    assert seen == [([STAY, DOWN], [None, (1, 4, 0, 2, 3)])]
    assert book.positions == [(0, 0), (1, 2)] and book.robots[0].absent == [0]
    assert book.robots[0].modes == [] and book.robots[0].lost


def test_a_corrected_report_after_a_bad_one_is_taken():
    """Check a bad report does not use up the robot's step: a good one is still accepted."""
    book = _book(1)
    assert book.offer(_msg(0, 0, DOWN, "a", preferences=[1, 1, 1, 1, 1]), 0) \
        == (False, "bad_action")
    assert book.offer(_msg(0, 0, DOWN, "a", preferences=[1, 4, 0, 2, 3]), 0)[0]
    book.close_step()
    assert book.positions == [(1, 0)] and book.success()


def test_miss_lost_and_rejoin():
    """Check a robot that misses the deadline stays, is lost, and a new instance rejoins."""
    book = _book()
    book.offer(_msg(0, 0, RIGHT, "a"), 0)
    book.offer(_msg(1, 0, DOWN, "b"), 1)
    book.close_step()
    book.offer(_msg(0, 1, DOWN, "a"), 0)
    assert book.waiting_for() == {1}
    closed = book.close_step()  # the deadline passed without robot 1
    assert closed["missed"] == [1] and closed["actions"] == [DOWN, STAY]
    assert book.robots[1].lost and book.waiting_for() == {0}
    book.offer(_msg(0, 2, DOWN, "a"), 0)
    assert book.all_reported()  # the lost robot is not waited for
    # A restarted robot 1 (new instance) takes over.
    assert book.offer(_msg(1, 2, STAY, "b2"), 1)[0]
    assert not book.robots[1].lost
    lost = book.lost_robots()
    assert lost == [{"robot": 1, "first_missed_step": 1, "missed_steps": [1],
                     "absent_steps": 1, "absent_spans": [[1, 1]],
                     "rejoined": [{"step": 2, "instance_id": "b2"}], "lost_at_end": False}]


def test_slow_robot_is_waited_for_again():
    """Check a stale message from a lost robot's own instance makes it live again."""
    book = _book()
    book.offer(_msg(0, 0, instance="a"), 0)
    book.close_step()
    assert book.robots[1].lost
    assert book.offer(_msg(1, 0, instance="b"), 1) == (False, "stale_step")
    assert not book.robots[1].lost and book.waiting_for() == {0, 1}
    assert book.lost_robots() == [{"robot": 1, "first_missed_step": 0, "missed_steps": [0],
                                   "absent_steps": 1, "absent_spans": [[0, 0]],
                                   "rejoined": [{"step": 1, "instance_id": "b"}],
                                   "lost_at_end": False}]


def test_cross_check_matches_received_and_served():
    """Check transfers i<-j are matched against j's late served_to report."""
    book = _book(3)
    book.offer(_msg(0, 0, instance="a", received=[1, 2]), 0)
    book.offer(_msg(1, 0, instance="b", received=[0]), 1)
    book.offer(_msg(2, 0, instance="c"), 2)
    book.close_step()
    book.begin_final_round()
    book.offer(_msg(0, 1, instance="a", served=[1]), 0)
    book.offer(_msg(1, 1, instance="b", served=[0]), 1)
    book.offer(_msg(2, 1, instance="c", served=[0, 1]), 2)
    check = book.cross_check()
    assert check["received"] == 3 and check["served"] == 4 and check["matched"] == 3
    assert check["served_not_received"] == [[0, 1, 2, 1]]
    assert not check["consistent"] and check["received_not_served"] == []
    assert book.messages["feature_request"] == 3 and book.messages["feature_reply"] == 3
    assert [r.transfers for r in book.robots] == [2, 1, 0]


def test_cross_check_accepts_a_late_reply_to_a_timed_out_request():
    """Check a reply served after its requester timed out (a cut link) is no mismatch."""
    book = _book(2)
    book.offer(_msg(0, 0, instance="a", failed=1, timed_out=1), 0)
    book.offer(_msg(1, 0, instance="b"), 1)
    book.close_step()
    book.begin_final_round()
    book.offer(_msg(0, 1, instance="a"), 0)
    book.offer(_msg(1, 1, instance="b", served=[0]), 1)
    check = book.cross_check()
    assert check["served_not_received"] == [[0, 0, 1, 1]] and check["consistent"]
    assert book.robots[0].requests_timed_out == 1


def test_cross_check_skips_replies_to_a_requester_that_never_reported():
    """Check a reply to a robot whose step report was lost (cut off) is no mismatch."""
    book = _book(2)
    book.offer(_msg(1, 0, instance="b"), 1)
    book.close_step()  # robot 0 (asked robot 1 at step 0) never reports step 0
    book.offer(_msg(0, 1, instance="a"), 0)
    book.offer(_msg(1, 1, instance="b", served=[0]), 1)
    check = book.cross_check()
    assert check["served_to_absent"] == [[0, 0, 1, 1]] and check["served_not_received"] == []
    assert check["consistent"]


def test_cross_check_unverified_without_report():
    """Check a transfer from a replier that never reported is unverified, not a mismatch."""
    book = _book(2)
    book.offer(_msg(0, 0, instance="a", received=[1]), 0)
    book.offer(_msg(1, 0, instance="b"), 1)
    book.close_step()
    book.begin_final_round()
    book.offer(_msg(0, 1, instance="a"), 0)
    book.close_step()  # robot 1 never reports
    check = book.cross_check()
    assert check["consistent"] and check["unverified"] == [[0, 0, 1, 1]]


@pytest.mark.parametrize("fields, reason", [
    ({"action": 200}, "bad_action"),                              # the probe: grid_sim died
    ({"mode": 9}, "bad_mode"),
    ({"received_from": [0]}, "bad_ids"),                          # itself
    ({"received_from": [7], "requests_sent": 1}, "bad_ids"),      # no robot of the case
    ({"served_to": [99]}, "bad_ids"),
    ({"requests_sent": 2 ** 32 - 1}, "bad_counters"),
    ({"requests_sent": 2, "requests_failed": 1, "requests_timed_out": 2}, "bad_counters"),
    ({"received_from": [1], "requests_sent": 0}, "bad_counters"),  # a reply never asked for
    ({"requests_sent": 1, "requests_failed": 3, "requests_timed_out": 0}, "bad_counters"),
    ({"decide_s": math.nan}, "bad_value"),
    ({"decide_s": -1.0}, "bad_value"),
    ({"decide_s": math.inf}, "bad_value"),
    ({"instance_id": ""}, "bad_instance"),
    ({"instance_id": "x" * 65}, "bad_instance"),
])
def test_a_malformed_action_is_rejected_counted_and_the_robot_stays(fields, reason):
    """Check every field is checked: the reason is counted, nothing else is believed.

    The robot counts as not having reported (it stays), its counters and the message
    totals are untouched, it claims no robot, and the episode goes on.
    """
    book = _book(3)
    bad = {**_msg(0, 0, DOWN, "intruder"), **fields}
    assert book.offer(bad, 0) == (False, reason)
    assert book.rejections[reason] == 1 and book.rejection_samples[0]["reason"] == reason
    robot = book.robots[0]
    assert robot.owner is None and robot.requests_sent == 0 and robot.transfers == 0
    assert book.messages["feature_request"] == book.messages["feature_reply"] == 0
    assert book.offer(_msg(1, 0, DOWN, "b"), 1)[0] and book.offer(_msg(2, 0, DOWN, "c"), 2)[0]
    closed = book.close_step()
    assert closed["missed"] == [0] and closed["actions"] == [STAY, DOWN, DOWN]
    assert book.positions[0] == (0, 0) and book.step == 1
    # The real robot 0 (another instance) is heard at the next step.
    assert book.offer(_msg(0, 1, DOWN, "a"), 0)[0]


def test_counters_that_add_up_are_accepted():
    """Check the counter rules let through what a robot reports after retries and refusals.

    Three peers: one answered after a retry, one refused, one never discovered
    (failed and timed out without a request on the wire).
    """
    book = _book(4)
    msg = _msg(0, 0, instance="a", received=[1], sent=3, failed=2, timed_out=1, served=[2])
    assert book.offer(msg, 0) == (True, "accepted")
    assert book.messages["feature_reply"] == 2  # the reply and the refusal


def test_refused_messages_are_counted_by_reason():
    """Check the node's own refusals (episode, signature, before step 0) count as actions."""
    book = _book()
    for reason in ("other_episode", "unsigned", "bad_signature", "not_started"):
        assert book.refuse(reason, _msg(0, 0), 0) == (False, reason)
        assert book.rejections[reason] == 1
    assert book.messages["action"] == 4 and book.waiting_for() == {0, 1}


def test_the_rejections_robots_report_are_kept():
    """Check the count a robot reports of what it rejected itself reaches the book."""
    book = _book()
    assert book.offer({**_msg(0, 0, instance="a"), "rejected": 5}, 0)[0]
    assert book.robots[0].reported_rejected == 5 and book.robots[1].reported_rejected == 0


def test_a_long_instance_id_is_kept_short_in_the_samples():
    """Check a sample of a rejected message keeps at most 64 characters of its instance."""
    book = _book()
    book.offer({**_msg(0, 0), "instance_id": "y" * 1000, "mode": 5}, 0)
    assert book.rejection_samples[0]["instance_id"] == "y" * 64
