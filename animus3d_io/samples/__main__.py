"""Regenerate the bundled sample PLY: ``python -m animus3d_io.samples``."""

from .. import Metadata, SplatAsset, save
from . import SAMPLE_DIR, figure_splats

if __name__ == "__main__":
    provenance = {"generator": "animus3d_io.samples.figure_splats(seed=0)"}
    asset = SplatAsset(figure_splats(), metadata=Metadata(name="figure", provenance=provenance))
    print(save(asset, SAMPLE_DIR / "figure.ply"))
