"""The parameter tables of the nodes: names, units, ranges, defaults, rule checks, and the builders of the core objects."""

__all__ = ['spec', 'tables']
