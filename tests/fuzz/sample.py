"""One fuzz input: the files of a file or folder, held in memory, and which of them the target opens."""

from __future__ import annotations

import hashlib
import shutil
from dataclasses import dataclass, field
from pathlib import Path


@dataclass
class Sample:
    """The bytes of an input and where the target starts reading.

    Attributes:
        files: relative path (``/``-separated) -> bytes; a folder input lists every file inside it
            (``seq/sequence.json``, ``seq/canonical.ply`` …).
        entry: the relative path the target is given: a file (``seed.glb``) or a folder (``seq``).
        notes: the mutations applied, in order, for the findings' record.
    """

    files: dict[str, bytes]
    entry: str
    notes: list[str] = field(default_factory=list)

    def copy(self) -> Sample:
        """A copy whose file table and notes can change without touching this one."""
        return Sample(dict(self.files), self.entry, list(self.notes))

    def digest(self) -> str:
        """A short SHA-256 of every path and its bytes (names a finding)."""
        h = hashlib.sha256()
        for name in sorted(self.files):
            h.update(name.encode() + b"\0" + len(self.files[name]).to_bytes(8, "little") + self.files[name])
        return h.hexdigest()[:12]

    def write_to(self, root: Path) -> Path:
        """Write every file under ``root`` (emptied first); returns the entry's path."""
        if root.exists():
            shutil.rmtree(root)
        root.mkdir(parents=True)
        for name, data in self.files.items():
            path = root / name
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(data)
        entry = root / self.entry
        entry.parent.mkdir(parents=True, exist_ok=True)
        if not entry.exists():  # every file of a folder was deleted: the folder itself stays
            entry.mkdir()
        return entry

    @staticmethod
    def read_from(root: Path, entry: str) -> Sample:
        """The sample whose files lie under ``root`` (what :meth:`write_to` wrote)."""
        files = {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}
        return Sample(files, entry)

    def size(self) -> int:
        """Total bytes."""
        return sum(len(b) for b in self.files.values())
