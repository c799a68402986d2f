"""grid_sim's watch over its ROS domain: robots not in the case, and a second grid_sim.

A mixin of :class:`~gatgs_ros.ros.grid_sim_node.GridSimNode`: it reads and writes the
node's books (``book``, ``_strangers``, ``_stranger_subs``, ``_others``) and ends the
node's episode when another one that started first runs on the same domain.
"""

from __future__ import annotations

import os
import re

from gatgs_msgs.msg import EpisodeStatus, RobotAction
from rclpy.duration import Duration

from . import protocol
from .node_runtime import EXIT_BAD_INPUT

ACTION_TOPIC_RE = re.compile(r"^/robot_(\d+)/action$")


class DomainWatch:
    """Strangers on robot topics and other grid_sims, for a grid_sim node."""

    def _scan_graph(self) -> None:
        """Subscribe to the action topic of every robot not in the case, and record it.

        A topic is recorded (with its publishers' nodes) when its first publisher is
        seen, so a stranger counts even when its one message went out before this
        subscription could hear it; every message heard later is rejected as
        ``unknown_robot``.
        """
        for name, _ in self.get_topic_names_and_types():
            match = ACTION_TOPIC_RE.match(name)
            if not match or int(match.group(1)) < self.book.num_robots:
                continue
            # The graph may know an endpoint before its node's name: names are added
            # on every scan, the unknown placeholder kept only while there is no name.
            names = {f"{p.node_namespace.rstrip('/')}/{p.node_name}"
                     for p in self.get_publishers_info_by_topic(name)}
            known = {n for n in names if "_UNKNOWN_" not in n}
            if name in self._stranger_subs:
                record = self._strangers[name]
                seen = {n for n in record["publishers"] if "_UNKNOWN_" not in n} | known
                record["publishers"] = sorted(seen or record["publishers"])
                continue
            publishers = sorted(known or names)
            self._strangers[name] = {"topic": name, "publishers": publishers,
                                     "first_seen_step": self.book.step}
            self.get_logger().warning(f"{name}: a robot that is not in the case (published "
                                      f"by {', '.join(publishers) or 'a node gone since'}); "
                                      "its messages are rejected")
            self._stranger_subs[name] = self.create_subscription(
                RobotAction, name, lambda msg: self._on_action(msg, None),
                protocol.step_qos(int(self.cfg["qos_depth"])))

    # -- a second grid_sim -------------------------------------------------------

    def _on_status(self, msg: EpisodeStatus) -> None:
        """Tell of another grid_sim running an episode on this domain; stop if started later.

        Its latched status reaches this node's subscription (and this one's reaches
        it), so both see each other.  An episode that started before this one and has
        ended is no conflict; one that started later is recorded even when ended, as
        the later one may have seen this one and stopped before its running status
        reached here (a latched topic keeps only the last).  With a fleet key, a
        status not signed with it may be a forgery: it is reported but stops nothing.
        """
        other = (float(msg.started_s), str(msg.episode_id))
        later = (self.started_s, self.episode_id) > other
        ended = msg.state in protocol.TERMINAL_STATES
        if other == (self.started_s, self.episode_id) or (ended and later) or \
                other in self._others:
            return
        trusted = self.key is None or self.key.check("status", msg, msg.signature) is None
        self._others[other] = {"episode_id": other[1], "started_s": other[0],
                               "signed": self.key is not None and trusted,
                               "this_one_stopped": later and trusted}
        domain = os.environ.get("ROS_DOMAIN_ID", "0")
        if not trusted:
            self.get_logger().warning(
                f"a status of another episode ({other[1]!r:.40}) not signed with this "
                f"fleet's key is on ROS_DOMAIN_ID={domain}: its messages are rejected")
        elif later:
            self.get_logger().fatal(
                f"another grid_sim runs episode {other[1]} on ROS_DOMAIN_ID={domain} "
                f"(started {self.started_s - other[0]:.1f} s before this one): this one "
                "stops; give each episode a domain of its own")
            self._publish_status(EpisodeStatus.STATE_FAILED,
                                 f"stopped: episode {other[1]} runs on this domain")
            self._state = "done"
            self.exit_code = EXIT_BAD_INPUT
            self._linger(self._the_other_heard)
        else:
            self.get_logger().warning(
                f"another grid_sim (episode {other[1]}, started {other[0] - self.started_s:.1f}"
                f" s after this one) is on ROS_DOMAIN_ID={domain}: it stops; its robots' "
                "messages are rejected (other_episode)")

    def _the_other_heard(self) -> bool:
        """Whether the other grid_sim has this one's last status.

        Stopping at once could leave before the other's subscription matched this
        publisher, and the other would never know a second episode was here.
        """
        grid_sims = [e for e in self.get_subscriptions_info_by_topic(protocol.STATUS_TOPIC)
                     if e.node_name == self.get_name()]  # this one's own and the other's
        return len(grid_sims) >= 2 and self.status_pub.wait_for_all_acked(Duration(seconds=1.0))
