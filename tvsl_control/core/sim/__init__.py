"""The plant integrated over T with the torque held, command timing and timing traces, the sampled loop, batch runs, scenarios, disturbances, metrics."""

__all__ = ['batch', 'batch_plant', 'command_timing', 'disturbance', 'end_stop', 'integrate', 'loop', 'metrics', 'plant', 'scenario', 'timing_trace']
