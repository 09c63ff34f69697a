"""Neural motion fields: a multi-resolution HexPlane with MLP decoders, evaluated in numpy.

A :class:`MotionField` is a frozen :class:`MotionFieldConfig` plus named float32 arrays; a
:class:`FieldDrivenMotion` puts one in ``SplatAsset.motion`` (the field is authoritative, baked frames
are a cache). :func:`evaluate` gives per-splat offsets at any time, :func:`bake` frames at any
rate, :func:`save_field` / :func:`load_field` store a field as ``.safetensors`` + JSON.
The same field is trained by ``animus3d_train.motion_field.TorchMotionField``.
See ``docs/motion_field.md``.
"""

from .bake import bake_field
from .config import HEAD_KINDS, PLANES, GridConfig, HeadConfig, MLPConfig, MotionFieldConfig, bounds_for
from .evaluate import FieldOffsets, apply_offsets, evaluate, evaluate_many
from .model import MotionField
from .motion import FieldDrivenMotion, FieldView, bake, bake_times, field_view, rebake, times_for_bake
from .storage import load_field, save_field

__all__ = [
    "HEAD_KINDS",
    "PLANES",
    "FieldDrivenMotion",
    "FieldOffsets",
    "FieldView",
    "GridConfig",
    "HeadConfig",
    "MLPConfig",
    "MotionField",
    "MotionFieldConfig",
    "apply_offsets",
    "bake",
    "bake_field",
    "bake_times",
    "bounds_for",
    "evaluate",
    "evaluate_many",
    "field_view",
    "load_field",
    "rebake",
    "save_field",
    "times_for_bake",
]


def __getattr__(name: str) -> object:
    if name == "FieldMotion":  # deprecated alias of FieldDrivenMotion, for one release
        from . import motion

        return motion.__getattr__(name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
