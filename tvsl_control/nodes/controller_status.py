"""What smc_controller reports about its loop: counters, /diagnostics, the exit summary.

A mixin of `SmcController` (nodes/smc_controller.py), which owns the counters it reads
(``answered``, ``duplicates``, ``dropped``, ``unsafe``, ``gaps``, ``timeouts``, ``motions``,
``stops``, ``saturated``) and the state they are judged by (``_idle``, ``_active``,
``_t0_ns``). The diagnostics' keys and levels are the module docstring's of smc_controller.
"""
from __future__ import annotations

import time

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

    def _gap(self, ns: int) -> None:
        """States were skipped (or the stamps do not advance by sample_time): counted, warned.

        The laws take their time from the stamps; the discrete TVSL's observer divides by the
        real spacing and skips its one-step prediction over such a gap
        (core/control/tvsl_discrete.py).
        """
        self.gaps += 1
        step = self._gap_ns = ns - self._last_ns
        said = self._gap_said
        if said is not None and abs(step - said[1]) * 100 <= self._T_ns:
            return  # this spacing was said (a plant of another period: every state a gap)
        now = time.monotonic()
        if said is not None and now - said[0] < WARN_EVERY:
            return  # throttled; said when it comes again
        self._gap_said = (now, step)
        self.get_logger().warn(
            f'joint_states stamps advanced by {step * 1e-9:.6g} s where sample_time is '
            f'{self._T:g} s: states skipped, or the plant runs at another period (then set '
            'sample_time to it); gaps of this spacing are not logged again, counted as '
            f'"stamp gaps" in /diagnostics and at exit ({self.gaps} so far)')

    def _not_taken(self, ns: int) -> None:
        """The answered state keeps coming again: the plant did not take the command (in
        lockstep it waits for one it accepts; arm_sim drops a command of the wrong length)."""
        self.get_logger().error(
            f'the state at stamp {ns * 1e-9:.6f} s came {self._resent + 1} times: the plant has '
            f'not taken the command that answered it ({self._n} values, for joints '
            f'{list(self._joints)}); a lockstep plant waits for one it accepts -- does it '
            'command these joints, in this order (its joints parameter)?',
            throttle_duration_sec=WARN_EVERY)

    def _gap_text(self) -> str:
        return (f'stamps {self._gap_ns * 1e-9:g} s apart at the last gap, sample_time '
                f'{self._T:g} s')

    def _counters(self) -> dict:
        c = {'answered': self.answered, 'duplicate stamps': self.duplicates,
             'dropped': sum(self.dropped.values())}
        c.update({f'dropped: {k}': v for k, v in self.dropped.items()})
        c.update({'non-finite law outputs replaced': self.unsafe, 'stamp gaps': self.gaps,
                  'state timeouts': self.timeouts, 'motions started': self.motions,
                  'motions designed ahead': self.designed_ahead,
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
                if k not in ('answered', 'motions started', 'motions designed ahead',
                             'trajectories received')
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
            if 'stamp gaps' in news:
                text += f' ({self._gap_text()})'
        else:
            level, text = DiagnosticStatus.OK, 'running'
        st = DiagnosticStatus(level=level, name=f'{self.get_name()}: control loop',
                              message=text, hardware_id=getattr(self._model_cache[1], 'name',
                                                                 self._values['model']))
        st.values = [KeyValue(key=k, value=str(v)) for k, v in now.items()]
        st.values.append(KeyValue(key='law', value=self._law_name))
        st.values.append(KeyValue(key='sample_time [s]', value=f'{self._T:g}'))
        if self._gap_ns is not None:
            st.values.append(KeyValue(key='last stamp gap [s]', value=f'{self._gap_ns * 1e-9:g}'))
        msg = DiagnosticArray(status=[st])
        msg.header.stamp = self.get_clock().now().to_msg()
        self._diag_pub.publish(msg)

    def log_summary(self) -> None:
        drops = ', '.join(f'{k}: {v}' for k, v in self.dropped.items()) or 'none'
        sat = ', '.join(f'{j}: {int(v)}' for j, v in zip(self._joints, self.saturated))
        self.get_logger().info(
            f'answered {self.answered} states, {self.duplicates} duplicate stamps, dropped '
            f'{drops}, {self.unsafe} non-finite law outputs replaced, {self.gaps} stamp gaps'
            f'{f" ({self._gap_text()})" if self.gaps else ""}, '
            f'{self.timeouts} state timeouts, {self.motions} motions, saturated steps {sat}'
            + (f', {self.designed_ahead} motions designed ahead' if self.designed_ahead else ''))
