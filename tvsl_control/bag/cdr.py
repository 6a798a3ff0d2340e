"""The offline encoders under their old names (bags of in-process runs, written without rclpy).

The layouts live in :mod:`tvsl_control.wire` (one module per type); these are aliases of its
``encode`` functions, kept so that code written against ``bag.cdr`` (the report's tests, a
branch being merged) reads the same. New code: ``from tvsl_control.wire import joint_state``.
"""
from ..wire.float64_multi_array import encode as float64_multi_array
from ..wire.joint_state import encode as joint_state

__all__ = ['joint_state', 'float64_multi_array']
