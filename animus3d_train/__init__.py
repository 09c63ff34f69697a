"""animus3d_train: the Animus3D trainer (Motion Score Distillation) on top of :mod:`animus3d_io`.

Needs the ``train`` extra (torch and friends). Submodules are imported on demand; importing this
package imports only :mod:`animus3d_io` (numpy), for the one version both share.
"""

from animus3d_io._version import __version__

__all__ = ["__version__"]
