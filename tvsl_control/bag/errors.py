"""The one error type of the bag package."""


class BagError(ValueError):
    """A bag cannot be written or read; the message is one line and names the bag."""
