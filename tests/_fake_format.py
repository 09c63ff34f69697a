"""A tiny test-only format: JSON of the means, used to test the table, detection and atomic saves."""

from __future__ import annotations

import json

import numpy as np

from animus3d_io import SplatAsset, Splats

MAGIC = b"FAKESPLAT\n"


def read(path, **options):
    data = json.loads(path.read_bytes()[len(MAGIC) :])
    s = Splats.empty(len(data["means"])).replace(means=np.asarray(data["means"], np.float32).reshape(-1, 3))
    return SplatAsset(s)


def write(asset, path, stage, fail_after_bytes: int | None = None, **options):
    tmp = stage.reserve(path)
    body = MAGIC + json.dumps({"means": asset.splats.means.tolist()}).encode()
    with open(tmp, "wb") as fh:
        if fail_after_bytes is not None:
            fh.write(body[:fail_after_bytes])
            fh.flush()
            raise OSError("disk full (simulated)")
        fh.write(body)
