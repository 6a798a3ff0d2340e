"""The arm: the protocols a law's model satisfies (interface), URDF -> Pinocchio model, D, C, G, friction, loading by name or path, the controller's joint view (subsets, order), the plant's position hold, continuous joints, the closed-form arms of the papers."""

__all__ = ['closed_form', 'errors', 'friction', 'interface', 'joint_view', 'load', 'model', 'position_hold', 'urdf_arm']
