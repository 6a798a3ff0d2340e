"""Paper 000's section 3 (and the torque-feasible and moving-start designs), paper 001's band and T_max, the stability region of the discrete TVSL."""

__all__ = ['lines', 'moving_start', 'stability', 'torque']
