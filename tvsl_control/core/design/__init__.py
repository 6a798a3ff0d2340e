"""Paper 000's section 3 (tvsl_lines; the torque-feasible and moving-start designs), paper 001's band and T_max (dsmc_band), the stability region of the discrete TVSL, their DesignError."""

__all__ = ['dsmc_band', 'errors', 'moving_start', 'stability', 'torque', 'tvsl_lines']
