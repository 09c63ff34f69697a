"""The estimate a long stage prints after its first step (issue 11: a CPU run of hours said nothing)."""

from __future__ import annotations

import pytest

pytest.importorskip("torch")

from animus3d_train.eta import StageClock, human_duration  # noqa: E402


class FakeClock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def _clock(steps: int, device: str = "cpu", threshold: float = 600.0) -> tuple[StageClock, FakeClock, list[str]]:
    fake, said = FakeClock(), []
    clock = StageClock(
        "stage 2 (motion score distillation)", steps, device, "--iters", said.append, threshold=threshold, clock=fake
    )
    return clock, fake, said


def test_a_long_stage_says_how_long_and_how_to_shorten_it_once() -> None:
    clock, fake, said = _clock(3000)
    fake.now += 2.5  # the first step took 2.5 s: 3000 steps take about 2 h 05 min
    clock.step_done(1)
    fake.now += 100.0
    clock.step_done(2)
    assert said == [
        "animus3d: stage 2 (motion score distillation) will take about 2 h 05 min (3,000 steps at "
        "2.50 s per step on cpu); to shorten it: --device cuda, fewer steps (--iters), a smaller "
        "--resolution (or fewer --frames)"
    ]
    assert clock.estimate == pytest.approx(7500.0)


def test_a_short_stage_says_nothing_and_cuda_gets_no_cuda_hint() -> None:
    clock, fake, said = _clock(100)
    fake.now += 2.0  # 200 s in all
    clock.step_done(1)
    assert said == [] and clock.estimate == pytest.approx(200.0)
    clock, fake, said = _clock(1000, device="cuda")
    fake.now += 1.0
    clock.step_done(1)
    assert len(said) == 1 and "--device cuda" not in said[0] and "on cuda" in said[0]


@pytest.mark.parametrize(
    ("seconds", "text"),
    [(12, "12 s"), (89.4, "89 s"), (600, "10 min"), (5399, "90 min"), (5400, "1 h 30 min"), (7500, "2 h 05 min")],
)
def test_human_duration(seconds: float, text: str) -> None:
    assert human_duration(seconds) == text


def test_the_trainer_prints_the_estimate_of_each_long_stage(tmp_path, capsys) -> None:
    from animus3d_train.trainer import Trainer

    from ._trainer_scenes import post_and_arm, tiny_config

    trainer = Trainer(tiny_config(iters=3, adapter_iters=2), post_and_arm(40), tmp_path / "run", quiet=True)
    trainer.long_stage_seconds = 0.0  # every stage counts as long here
    trainer.run()
    err = capsys.readouterr().err
    assert "animus3d: stage 1 (static adapter) will take about" in err and "fewer steps (--adapter-iters)" in err
    assert "animus3d: stage 2 (motion score distillation) will take about" in err and "(3 steps at" in err
    assert err.count("will take about") == 2
