"""The error of a design input that breaks a rule of either paper's method."""

__all__ = ['DesignError']


class DesignError(ValueError):
    """A design input breaks a rule of the method; the message names the rule."""
