"""tvsl_demo's planner: a scenario's trajectories sent on ``smc_controller/joint_trajectory``.

A scenario file may hold a ``tvsl_demo`` section, in the ROS parameter form the nodes' own
sections use (so the file still passes to them with ``--params-file``; they ignore it)::

    tvsl_demo:
      ros__parameters:
        trajectories: [reach, sweep, home]        # sent in this order
        reach:
          joint_names: [joint1, joint2, joint3]
          time_from_start: [1.0, 2.0]              # [s], one per point
          positions: [0.6, 0.0, 0.15, 0.9, -0.4, 0.05]  # len(joint_names) per point, point by point
          velocities: [0.3, 0.2, 0.0, 0.0, 0.0, 0.0]    # optional, the same shape
          accelerations: [...]                          # optional (with velocities)

`Planner` is a plain rclpy participant of the demo process, as a user's planner would be: the
first trajectory goes out before arm_sim's first state (``header.stamp`` zero: the controller
takes it in at the first state); each next one as soon as the controller announces the
previous one's motion on ``smc_controller/motion``, stamped at that motion's start plus the
previous trajectory's last ``time_from_start``: they follow each other without a gap, each
from the reference state where the previous one ends (docs/user-guide.md, "Trajectories"). The controller
holds one trajectory pending at a time, so the next one is not sent earlier.
"""
from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from ..core.sim.scenario import ScenarioError


@dataclass(frozen=True)
class DemoTrajectory:
    """One trajectory of a scenario's ``tvsl_demo`` section; arrays (m, n) per point [rad | m,
    rad/s | m/s, rad/s^2 | m/s^2], None where not given."""

    name: str
    joint_names: tuple
    times: tuple
    positions: np.ndarray
    velocities: np.ndarray | None = None
    accelerations: np.ndarray | None = None

    @property
    def duration(self) -> float:
        """The last point's time_from_start [s]."""
        return float(self.times[-1])

    def message(self, stamp_ns: int = 0):
        """The trajectory_msgs/JointTrajectory, ``header.stamp`` = `stamp_ns` [ns]."""
        from builtin_interfaces.msg import Duration
        from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
        msg = JointTrajectory()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(stamp_ns), 1_000_000_000)
        msg.joint_names = list(self.joint_names)
        for i, t in enumerate(self.times):
            p = JointTrajectoryPoint()
            p.positions = self.positions[i].tolist()
            if self.velocities is not None:
                p.velocities = self.velocities[i].tolist()
            if self.accelerations is not None:
                p.accelerations = self.accelerations[i].tolist()
            sec, nsec = divmod(int(round(t * 1e9)), 1_000_000_000)
            p.time_from_start = Duration(sec=sec, nanosec=nsec)
            msg.points.append(p)
        return msg


def load_trajectories(path) -> list[DemoTrajectory]:
    """The trajectories of the ``tvsl_demo`` section of the scenario file at `path` (none: []).

    Raises
    ------
    ScenarioError
        A trajectory that is not of the section's shape (the controller checks the rest).
    """
    doc = yaml.safe_load(Path(path).read_text()) or {}
    sec = ((doc.get('tvsl_demo') or {}).get('ros__parameters') or {})
    out = []
    for name in sec.get('trajectories') or []:
        t = sec.get(name)
        if not isinstance(t, dict):
            raise ScenarioError(f'{path}: tvsl_demo.trajectories names {name!r}, which has no '
                                'section of its own')
        names = tuple(str(x) for x in t.get('joint_names') or [])
        times = tuple(float(x) for x in t.get('time_from_start') or [])
        n, m = len(names), len(times)
        if not n or not m:
            raise ScenarioError(f'{path}: tvsl_demo.{name} needs joint_names and '
                                'time_from_start')

        def rows(key, required=False):
            v = t.get(key)
            if v is None and not required:
                return None
            a = np.asarray(v if v is not None else [], dtype=float)
            if a.size != n * m:
                raise ScenarioError(f'{path}: tvsl_demo.{name}.{key} has {a.size} values, '
                                    f'{m} points of {n} joints need {n * m}')
            return a.reshape(m, n)

        out.append(DemoTrajectory(str(name), names, times, rows('positions', True),
                                  rows('velocities'), rows('accelerations')))
    return out


class Planner:
    """Sends `trajectories` one after another (module docstring), in a thread of its own.

    ``sent`` lists (name, header.stamp [ns]) as published, ``taken`` the stamp [ns] of the
    motion each started (its take-in), in order.
    """

    def __init__(self, trajectories: list[DemoTrajectory], name: str = 'tvsl_demo_planner'):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile
        from sensor_msgs.msg import JointState
        from trajectory_msgs.msg import JointTrajectory

        from ..nodes.dds import apply_dds_profile
        apply_dds_profile()
        self.trajectories = list(trajectories)
        self.sent: list[tuple[str, int]] = []
        self.taken: list[int] = []
        self._lock = threading.Lock()
        self.context = rclpy.Context()
        rclpy.init(context=self.context, args=['--ros-args', '--disable-rosout-logs'])
        self.node = rclpy.create_node(name, context=self.context)
        self.pub = self.node.create_publisher(JointTrajectory, '/smc_controller/joint_trajectory',
                                              QoSProfile(depth=10))
        self.node.create_subscription(JointState, '/smc_controller/motion', self._on_motion,
                                      QoSProfile(depth=100))
        self._executor = SingleThreadedExecutor(context=self.context)
        self._executor.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while self.context.ok():
            try:
                self._executor.spin_once(timeout_sec=0.05)
            except Exception:  # noqa: BLE001 -- shutdown while waiting
                if not self.context.ok():
                    return
                raise

    def wait_matched(self, count: int, timeout: float, give_up=None) -> bool:
        """Until `count` subscribers (the controller and the recorder) match the publisher;
        False on timeout or as soon as `give_up()` is true."""
        deadline = time.monotonic() + timeout
        while self.pub.get_subscription_count() < count:
            if time.monotonic() > deadline or (give_up is not None and give_up()):
                return False
            time.sleep(0.05)
        return True

    def _publish(self, k: int, stamp_ns: int) -> None:
        from rclpy.duration import Duration
        self.sent.append((self.trajectories[k].name, int(stamp_ns)))
        self.pub.publish(self.trajectories[k].message(stamp_ns))
        self.pub.wait_for_all_acked(Duration(seconds=5.0))

    def send_first(self) -> None:
        """The first trajectory, stamp zero (before arm_sim's first state)."""
        with self._lock:
            if self.trajectories:
                self._publish(0, 0)

    def _on_motion(self, msg) -> None:
        s = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        with self._lock:
            if len(self.taken) == len(self.sent) or s < self.sent[-1][1]:
                return  # a motion of the running trajectory (a tvsl waypoint), not a take-in
            self.taken.append(s)
            k = len(self.taken)
            if k < len(self.trajectories):
                self._publish(k, s + round(self.trajectories[k - 1].duration * 1e9))

    def summary(self) -> str:
        """One line per trajectory: its stamp and the state that took it in."""
        lines = []
        for i, (name, stamp) in enumerate(self.sent):
            got = (f'taken in at {self.taken[i] * 1e-9:.3f} s' if i < len(self.taken)
                   else 'not taken in before the end')
            when = f'stamped {stamp * 1e-9:.3f} s' if stamp else 'stamp 0 (the next state)'
            lines.append(f'trajectory {name}: {len(self.trajectories[i].times)} points over '
                         f'{self.trajectories[i].duration:g} s, {when}, {got}')
        return '\n'.join(lines)

    def close(self) -> None:
        self.context.try_shutdown()
        self._thread.join(timeout=5.0)
