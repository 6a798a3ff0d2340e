"""Maintainers' tools beside the package (not installed): the soak (make soak), the
docs' generated tables (readme_tables), the URDF robot sweep (robot_sweep)."""
