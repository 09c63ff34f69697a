"""The ``animus3d`` command."""
