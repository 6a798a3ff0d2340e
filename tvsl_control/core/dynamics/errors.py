"""The error of an arm model that cannot be built or used."""

__all__ = ['ModelError']


class ModelError(ValueError):
    """A model cannot be built or used: unknown builtin, bad URDF path or content, bad sizes."""
