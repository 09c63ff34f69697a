"""The torch-side subcommands of ``animus3d``: ``animate``, ``demo`` and ``preview``.

Each module has ``add_arguments(parser)`` and ``run(args) -> int``; ``animus3d_io.cli.main``
imports them only when called.
"""
