"""animus3d_train: the Animus3D trainer (Motion Score Distillation) on top of :mod:`animus3d_io`.

Needs the ``train`` extra (torch and friends). Submodules are imported on demand; importing this
package imports nothing heavy.
"""

__version__ = "0.1.0"
