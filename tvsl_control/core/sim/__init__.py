"""The plant integrated over T with the torque held (the hybrid stick/slip RK4 step, its steppers and friction events), command timing and timing traces, the sampled loop and its result (one type for a simulated or recorded motion), batch runs, scenarios, disturbances, metrics."""

__all__ = ['batch', 'batch_plant', 'command_timing', 'disturbance', 'end_stop', 'friction_events', 'integrate', 'loop', 'metrics', 'plant', 'result', 'rk4', 'scenario', 'timing_trace']
