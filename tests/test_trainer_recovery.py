"""With the reference prior (an exact Gaussian denoiser, NOT a video model), MSD recovers a known
motion; with its sign flipped it moves away from it."""

from __future__ import annotations

import pytest

pytest.importorskip("torch")

from animus3d_train import guidance  # noqa: E402
from animus3d_train.trainer import Trainer  # noqa: E402

from ._trainer_scenes import post_and_arm, tiny_config  # noqa: E402

RECOVERY_BOUND = 0.25
"""Stated bound: after 100 steps the mean distance of the moved splats to their ground-truth
positions is below 25 % of the ground-truth displacement (measured: ≈ 0.09 – 0.15)."""


ADAPTER_ITERS = 10
"""Stage-1 steps of these runs (``tiny_config``'s 40 cost 12 s a run and change nothing asserted here)."""


def _run(tmp_path, iters, name):
    config = tiny_config(iters=iters, motion="translate", adapter_iters=ADAPTER_ITERS)
    trainer = Trainer(config, post_and_arm(300), tmp_path / name, quiet=True)
    return trainer.run()


def test_msd_recovers_a_translation(tmp_path):
    result = _run(tmp_path, 100, "ok")
    rec = result.recovery
    assert rec is not None and rec["baseline"] == pytest.approx(0.1, rel=1e-3)
    assert rec["relative"] < RECOVERY_BOUND, rec
    errors = [r["recovery_error"] for r in result.records if r["stage"] == 2]
    assert errors[-1] < 0.5 * errors[0]


def test_flipped_msd_sign_makes_the_error_worse(tmp_path, monkeypatch):
    monkeypatch.setattr(guidance.msd, "motion_direction", lambda eps_dynamic, eps_static: eps_static - eps_dynamic)
    result = _run(tmp_path, 30, "flipped")
    rec = result.recovery
    assert rec["relative"] > 1.0, rec  # further from the truth than not moving at all
    errors = [r["recovery_error"] for r in result.records if r["stage"] == 2]
    assert errors[-1] > errors[0]


def test_prefetched_means_are_the_means_rendered_on_demand(tmp_path, monkeypatch):
    """The reference prior renders its means on a second thread when the trainer prefetches them;
    the run is the same, step for step, as one where every mean is rendered when guidance asks."""
    from animus3d_train.priors.reference import ReferencePrior

    calls = []
    real = ReferencePrior.prefetch

    def counted(self, cameras):  # noqa: ANN001, ANN202
        calls.append(cameras)
        return real(self, cameras)

    monkeypatch.setattr(ReferencePrior, "prefetch", counted)
    with_prefetch = _run(tmp_path, 3, "prefetch")
    assert len(calls) == 3
    monkeypatch.setattr(ReferencePrior, "prefetch", lambda self, cameras: None)
    on_demand = _run(tmp_path, 3, "on_demand")
    errors = [[r["recovery_error"] for r in res.records if r["stage"] == 2] for res in (with_prefetch, on_demand)]
    assert errors[0] == errors[1] and len(errors[0]) == 3
