"""Mutate a whole input: one to eight file-level mutations stacked, then the kind's fix-ups.

A folder input (a PLY sequence, a glTF with its ``.bin``, a checkpoint) has several files; each round
picks one (JSON manifests more often: they steer every other file) and mutates it with
:func:`tests.fuzz.structured.mutate_file`, splicing from the file of the same name in another seed.
Now and then a round removes a file, or copies one file over another, instead.
"""

from __future__ import annotations

import random
from collections.abc import Callable, Sequence

from .sample import Sample
from .structured import mutate_file

Fixup = Callable[[random.Random, Sample], None]
"""Edits a mutated sample in place (e.g. re-seals a checkpoint's digests so its deeper checks run)."""

ROUNDS = (1, 2, 3, 4, 8)
ROUND_WEIGHTS = (5.0, 3.0, 2.0, 1.0, 0.5)


def _weight(name: str) -> float:
    return 3.0 if name.endswith((".json", ".gltf")) else 1.0


def _donor(rng: random.Random, name: str, donors: Sequence[Sample]) -> bytes | None:
    """The file called ``name`` in a random other seed, else one with its suffix, else None."""
    if not donors:
        return None
    other = rng.choice(donors)
    if name in other.files:
        return other.files[name]
    suffix = name[name.rfind(".") :] if "." in name else ""
    same = [n for n in other.files if suffix and n.endswith(suffix)]
    return other.files[rng.choice(same)] if same else None


def _file_op(rng: random.Random, sample: Sample) -> str:
    """Remove a file that is not the entry, or copy one file's bytes over another's."""
    names = sorted(sample.files)
    removable = [n for n in names if n != sample.entry]
    if removable and rng.random() < 0.5:
        gone = rng.choice(removable)
        del sample.files[gone]
        return f"removed {gone}"
    src, dst = rng.choice(names), rng.choice(names)
    sample.files[dst] = sample.files[src]
    return f"copied {src} over {dst}"


def mutate_sample(
    rng: random.Random, seed: Sample, donors: Sequence[Sample] = (), fixups: Sequence[Fixup] = ()
) -> Sample:
    """A mutated copy of ``seed``; ``notes`` lists what was done.

    Args:
        rng: the input's own generator (its seed replays the input).
        seed: the sample to start from.
        donors: other seeds of the same kind, for splices.
        fixups: run on the result, in order.
    """
    out = seed.copy()
    for _ in range(rng.choices(ROUNDS, weights=ROUND_WEIGHTS)[0]):
        if len(out.files) > 1 and rng.random() < 0.04:
            out.notes.append(_file_op(rng, out))
            continue
        names = sorted(out.files)
        if not names:
            break
        name = rng.choices(names, weights=[_weight(n) for n in names])[0]
        data, note = mutate_file(rng, name, out.files[name], _donor(rng, name, donors))
        out.files[name] = data
        out.notes.append(f"{name}: {note}")
    for fix in fixups:
        fix(rng, out)
    return out
