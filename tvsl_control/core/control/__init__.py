"""The laws (one module each) and their parts: lines and laws (5)/(6), the discrete TVSL, DLSMC/DTSMC, the fixed line, the observer, the inertia estimate, the delay prediction, the stop command, what the controller tracks (set-points, trajectories)."""

__all__ = ['delay', 'dsmc', 'fixed_line', 'hold', 'inertia_estimate', 'law', 'observer', 'reference', 'trajectory', 'tvsl', 'tvsl_discrete']
