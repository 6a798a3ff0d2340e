"""What smc_controller reports about its loop: counters, /diagnostics, the exit summary.

A mixin of `SmcController` (nodes/smc_controller.py), which owns the counters it reads
(``answered``, ``duplicates``, ``dropped``, ``unsafe``, ``gaps``, ``timeouts``, ``motions``,
``stops``, ``saturated``) and the state they are judged by (``_idle``, ``_active``,
``_t0_ns``). The diagnostics' keys and levels are the module docstring's of smc_controller.
"""
from __future__ import annotations

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

from . import lifecycle

WARN_EVERY = 2.0  # s between repeated warnings of one kind


class ControllerStatus:
    """Counters -> warnings, /diagnostics and the exit summary of the controller node."""

    def _on_saturated(self, sat) -> None:
        self.saturated += sat
        names = [j for j, s in zip(self._joints, sat) if s]
        self.get_logger().warn(
            f'torque saturated at effort_limits on {", ".join(names)} (steps so far: '
            f'{dict(zip(self._joints, self.saturated.tolist()))})',
            throttle_duration_sec=WARN_EVERY)

    def _counters(self) -> dict:
        c = {'answered': self.answered, 'duplicate stamps': self.duplicates,
             'dropped': sum(self.dropped.values())}
        c.update({f'dropped: {k}': v for k, v in self.dropped.items()})
        c.update({'non-finite law outputs replaced': self.unsafe, 'stamp gaps': self.gaps,
                  'state timeouts': self.timeouts, 'motions started': self.motions,
                  'stop commands': self.stops,
                  'trajectories received': self._traj.received,
                  'trajectories refused': sum(self._traj.refused.values())})
        c.update({f'trajectories refused: {k}': v for k, v in self._traj.refused.items()})
        c.update({f'saturated steps: {j}': int(v) for j, v in zip(self._joints, self.saturated)})
        return c

    def _publish_diagnostics(self) -> None:
        """One DiagnosticStatus: OK, WARN if a state was dropped, a law output replaced, a gap
        seen or a torque saturated since the last message, ERROR while joint_states are stale."""
        now = self._counters()
        last = self._diag_last or {}
        self._diag_last = now
        news = [k for k, v in now.items()
                if k not in ('answered', 'motions started', 'trajectories received')
                and not k.startswith(('dropped: ', 'trajectories refused: '))
                and v > last.get(k, 0)]
        if self._idle:
            level, text = DiagnosticStatus.ERROR, (f'no joint_states for {self._timeout:g} s: '
                                                   'stop command published, waiting for states')
        elif not self._active:
            level, text = DiagnosticStatus.OK, f'lifecycle state {lifecycle.state_label(self)}'
        elif self._t0_ns is None:
            level, text = DiagnosticStatus.OK, 'waiting for joint_states'
        elif news:
            level, text = DiagnosticStatus.WARN, 'since the last report: ' + ', '.join(news)
        else:
            level, text = DiagnosticStatus.OK, 'running'
        st = DiagnosticStatus(level=level, name=f'{self.get_name()}: control loop',
                              message=text, hardware_id=getattr(self._model_cache[1], 'name',
                                                                 self._values['model']))
        st.values = [KeyValue(key=k, value=str(v)) for k, v in now.items()]
        st.values.append(KeyValue(key='law', value=self._law_name))
        msg = DiagnosticArray(status=[st])
        msg.header.stamp = self.get_clock().now().to_msg()
        self._diag_pub.publish(msg)

    def log_summary(self) -> None:
        drops = ', '.join(f'{k}: {v}' for k, v in self.dropped.items()) or 'none'
        sat = ', '.join(f'{j}: {int(v)}' for j, v in zip(self._joints, self.saturated))
        self.get_logger().info(
            f'answered {self.answered} states, {self.duplicates} duplicate stamps, dropped '
            f'{drops}, {self.unsafe} non-finite law outputs replaced, {self.gaps} stamp gaps, '
            f'{self.timeouts} state timeouts, {self.motions} motions, saturated steps {sat}')
