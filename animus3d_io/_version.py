"""The version of the ``animus3d`` distribution, written once.

``pyproject.toml`` reads it (``[tool.setuptools.dynamic]``); :mod:`animus3d_io` and
:mod:`animus3d_train` re-export it. Modules inside the package (formats too) import it from here,
not from the package root.
"""

__version__ = "0.1.0"
