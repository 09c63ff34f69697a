"""How long a stage will take, said once, early: after a stage's first step the trainer knows the time
per step, and a run that will take longer than :data:`LONG_STAGE_SECONDS` says so, with the ways to
shorten it, instead of running silently for hours."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

LONG_STAGE_SECONDS = 600.0
"""A stage whose estimate exceeds this (10 minutes) prints the estimate and how to shorten it."""


def human_duration(seconds: float) -> str:
    """``"45 s"``, ``"12 min"``, ``"2 h 05 min"``."""
    if seconds < 90:
        return f"{seconds:.0f} s"
    minutes = seconds / 60
    if minutes < 90:
        return f"{minutes:.0f} min"
    hours, rest = divmod(int(round(minutes)), 60)
    return f"{hours} h {rest:02d} min"


@dataclass
class StageClock:
    """Times one stage and reports its estimate once, after its first step.

    Attributes:
        stage: e.g. ``"stage 2 (motion score distillation)"``.
        steps: steps this call of the stage will run.
        device: the torch device, named in the message (``"cpu"`` adds the ``--device cuda`` hint).
        steps_flag: the command-line flag that sets this stage's steps (``--iters``, ``--adapter-iters``).
        notice: where the message goes (the trainer writes it above its progress bar).
        threshold: seconds above which the estimate is printed.
        clock: seconds, monotonic (replaceable in tests).
    """

    stage: str
    steps: int
    device: str
    steps_flag: str
    notice: Callable[[str], None]
    threshold: float = LONG_STAGE_SECONDS
    clock: Callable[[], float] = time.perf_counter
    start: float = field(init=False)
    estimate: float | None = field(init=False, default=None)

    def __post_init__(self) -> None:
        self.start = self.clock()

    def step_done(self, done: int) -> None:
        """Call after each step; ``done`` counts the steps this call has run (1 after the first)."""
        if self.estimate is not None or done < 1:
            return
        per_step = (self.clock() - self.start) / done
        self.estimate = per_step * self.steps
        if self.estimate > self.threshold:
            self.notice(self.message(per_step, self.estimate))

    def message(self, per_step: float, estimate: float) -> str:
        """The estimate (seconds) and the ways to shorten the stage."""
        hints = []
        if self.device == "cpu":
            hints.append("--device cuda")
        hints += [f"fewer steps ({self.steps_flag})", "a smaller --resolution (or fewer --frames)"]
        return (
            f"animus3d: {self.stage} will take about {human_duration(estimate)} "
            f"({self.steps:,} steps at {per_step:.2f} s per step on {self.device}); "
            f"to shorten it: {', '.join(hints)}"
        )
