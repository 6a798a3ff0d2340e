"""The arm: URDF -> Pinocchio model, D, C, G, friction, joint views (subsets, order), continuous joints, the closed-form arms of the papers."""

__all__ = ['closed_form', 'model', 'reduced', 'urdf_arm']
