"""Format-aware mutations: they parse what they can, edit one meaningful thing, and write it back whole.

A blind bit flip rarely gets past a JSON parser or a container's length fields; these keep the file
well-formed up to the one thing they change, so the readers' deeper checks are reached:

- JSON (glTF, ``sequence.json``, a safetensors header, checkpoint JSON, a config held as a JSON string
  inside JSON): one value replaced by an interesting one of another size, sign or type, a key deleted
  or added, an array shortened or lengthened, or raw text (``NaN``, ``1e400``, 400 digits, deep
  nesting) that :mod:`json` itself would not write;
- GLB and safetensors: the JSON chunk or header edited as above and the container's lengths fixed;
- PLY: a header line (an element count, a property type or name, the format line, a comment) or an
  ASCII body token;
- usda: a number, a word or a bracket of the text;
- usdc: an integer at a section start or in the table of contents;
- usdz: an inner layer mutated as its own format, and the package rebuilt with 64-byte alignment.

Every mutator is ``(rng, data, donor) -> (new data, note)``, as in :mod:`tests.fuzz.mutate`; one that
cannot parse its input falls back to a blind mutation and says so.
"""

from __future__ import annotations

import copy
import io
import json
import random
import re
import struct
import warnings
import zipfile
from collections import deque
from collections.abc import Callable
from typing import Any

from . import mutate

_RAW = "\x00fuzz-raw\x00"  # a string json.dumps writes as "\u0000fuzz-raw\u0000", swapped for raw text after
_RAW_DUMPED = json.dumps(_RAW)

RAW_JSON = (
    "NaN",
    "Infinity",
    "-Infinity",
    "1e400",
    "-1e400",
    "1" + "0" * 400,
    "-0",
    "1.0e-400",
    "0.1e1",
    "[" * 65 + "]" * 65,
    "[" * 200 + "]" * 200,
    "[" * 100_000 + "]" * 100_000,
    '{"a": ' * 70 + "1" + "}" * 70,
)
"""Text :func:`json.dumps` never writes: non-finite numbers, overflows, negative zero, deep nesting."""

INTERESTING_VALUES: tuple[Any, ...] = (0, 1, -1, 2, 3, 255, 256, 65535, 2**31 - 1, 2**31, 2**32, 2**53 + 1, 2**63,
                                       -(2**63) - 1, 10**12, 0.5, -0.5, 1e308, -1e308, 5e-324, "", "a" * 300,
                                       "é" * 200, "../../x", "/etc/passwd", "a\u0000b", "data:;base64,AAAA",
                                       "x.bin", None, True, False, [], {}, [0], [[]], {"": None})  # fmt: skip
"""Values written over a JSON node: sizes, signs, overflows, odd strings and paths, other types."""


# ------------------------------------------------------------------------------------------------ JSON
def _nodes(doc: Any, limit: int = 20_000) -> list[tuple[Any, Any, str]]:
    """``(container, key, pointer)`` of every value under ``doc`` (breadth first, at most ``limit``)."""
    out: list[tuple[Any, Any, str]] = []
    queue: deque[tuple[Any, str]] = deque([(doc, "")])
    while queue and len(out) < limit:
        node, pointer = queue.popleft()
        items = node.items() if isinstance(node, dict) else enumerate(node) if isinstance(node, list) else ()
        for key, value in items:
            here = f"{pointer}/{key}"
            out.append((node, key, here))
            if isinstance(value, (dict, list)):
                queue.append((value, here))
    return out


def _new_value(rng: random.Random, old: Any, others: list[Any]) -> tuple[Any, str | None]:
    """``(value, raw text or None)`` to put where ``old`` was."""
    roll = rng.random()
    if roll < 0.15:
        return _RAW, rng.choice(RAW_JSON)
    if roll < 0.3 and others:
        return rng.choice(others), None  # another node's value: a type or size confusion
    if isinstance(old, bool):
        return rng.choice((not old, 0, 1, "true", None)), None
    if isinstance(old, int) and rng.random() < 0.6:
        return rng.choice((old + 1, old - 1, old * 2, -old, old + 2**32, 0, 2**31, 10**12)), None
    if isinstance(old, float) and rng.random() < 0.5:
        return rng.choice((-old, old * 1e30, 0.0, -1.0, int(old) if abs(old) < 1e18 else 0)), None
    if isinstance(old, list) and old and rng.random() < 0.6:
        changed = list(old)
        action = rng.choice(("drop", "dup", "reverse", "append"))
        if action == "drop":
            changed.pop(rng.randrange(len(changed)))
        elif action == "dup":
            changed.insert(rng.randrange(len(changed) + 1), rng.choice(changed))
        elif action == "reverse":
            changed.reverse()
        else:
            changed.append(rng.choice(INTERESTING_VALUES))
        return changed, None
    if isinstance(old, str) and old[:1] in "{[" and rng.random() < 0.7:
        try:  # JSON held in a string (a motion field config in a safetensors header …): mutate inside it
            inner = json.loads(old)
        except ValueError:
            inner = None
        if inner is not None:
            text, _ = mutate_json_text(rng, old.encode())
            return text.decode("utf-8", "replace"), None
    return rng.choice(INTERESTING_VALUES), None


def mutate_json_value(rng: random.Random, doc: Any) -> tuple[Any, str | None, str]:
    """``(doc, raw text or None, note)``: one node of ``doc`` changed, deleted, or a key added."""
    nodes = _nodes(doc)
    if not nodes:
        return rng.choice(INTERESTING_VALUES), None, "whole document replaced"
    container, key, pointer = rng.choice(nodes)
    roll = rng.random()
    if roll < 0.12:
        del container[key]
        return doc, None, f"deleted {pointer}"
    if roll < 0.18 and isinstance(container, dict):
        container[rng.choice(("extra", "", "buffers", "__proto__", "x" * 100))] = copy.deepcopy(
            rng.choice(INTERESTING_VALUES)
        )
        return doc, None, f"added a key beside {pointer}"
    others = [c[k] for c, k, _ in rng.sample(nodes, min(len(nodes), 8))]
    value, raw = _new_value(rng, container[key], others)
    container[key] = copy.deepcopy(value)  # never a node's own ancestor, never shared
    shown = raw[:24] if raw is not None else repr(value)[:40]
    return doc, raw, f"{pointer} := {shown}"


def mutate_json_text(rng: random.Random, data: bytes) -> tuple[bytes, str]:
    """One JSON-aware edit of ``data``; blind when it does not parse."""
    try:
        doc = json.loads(data)
    except (ValueError, RecursionError):
        return mutate.generic(rng, data)
    doc, raw, note = mutate_json_value(rng, doc)
    indent = 1 if data[:3].startswith(b"{\n") else None
    text = json.dumps(doc, indent=indent, ensure_ascii=rng.random() < 0.5, allow_nan=True)
    if raw is not None:
        text = text.replace(_RAW_DUMPED, raw, 1)
    return text.encode("utf-8"), f"json {note}"


def json_mutator(rng: random.Random, data: bytes, donor: bytes | None = None) -> tuple[bytes, str]:
    """:func:`mutate_json_text` as a mutator."""
    return mutate_json_text(rng, data)


# ------------------------------------------------------------------------------------------- containers
def _glb_chunks(data: bytes) -> list[tuple[int, bytes]] | None:
    """``[(type, payload)]`` of a GLB, or None when its container does not parse."""
    if len(data) < 12 or data[:4] != b"glTF":
        return None
    chunks, at = [], 12
    while at + 8 <= len(data):
        size, kind = struct.unpack_from("<II", data, at)
        if at + 8 + size > len(data):
            return None
        chunks.append((kind, data[at + 8 : at + 8 + size]))
        at += 8 + size
    return chunks or None


def _pack_glb(version: bytes, chunks: list[tuple[int, bytes]]) -> bytes:
    body = b""
    for kind, payload in chunks:
        pad = (b" " if kind == 0x4E4F534A else b"\0") * (-len(payload) % 4)
        payload += pad
        body += struct.pack("<II", len(payload), kind) + payload
    return b"glTF" + version + struct.pack("<I", 12 + len(body)) + body


def glb_mutator(rng: random.Random, data: bytes, donor: bytes | None = None) -> tuple[bytes, str]:
    """Edit the GLB's JSON chunk (mostly) or its binary chunk, then fix every length field."""
    chunks = _glb_chunks(data)
    if chunks is None:
        return mutate.generic(rng, data, donor)
    index = 0 if rng.random() < 0.75 or len(chunks) == 1 else rng.randrange(1, len(chunks))
    kind, payload = chunks[index]
    if kind == 0x4E4F534A:
        payload, note = mutate_json_text(rng, payload.rstrip(b" "))
    else:
        payload, note = mutate.generic(rng, payload)
    chunks[index] = (kind, payload)
    return _pack_glb(data[4:8], chunks), f"glb chunk {index}: {note}"


def safetensors_mutator(rng: random.Random, data: bytes, donor: bytes | None = None) -> tuple[bytes, str]:
    """Edit the safetensors header JSON (dtype, shape, offsets, metadata) and fix its length prefix."""
    if len(data) < 8:
        return mutate.generic(rng, data, donor)
    size = struct.unpack_from("<Q", data)[0]
    if size > len(data) - 8:
        return mutate.generic(rng, data, donor)
    header, body = data[8 : 8 + size], data[8 + size :]
    header, note = mutate_json_text(rng, header.rstrip(b" "))
    return struct.pack("<Q", len(header)) + header + body, f"safetensors header: {note}"


# ----------------------------------------------------------------------------------------------- PLY
PLY_TYPES = ("char", "uchar", "short", "ushort", "int", "uint", "float", "double", "int8", "uint8", "int16",
             "uint16", "int32", "uint32", "float32", "float64", "bogus", "list uchar float", "list int int",
             "list uint float", "list uchar uchar")  # fmt: skip
PLY_FORMATS = (b"format ascii 1.0", b"format binary_little_endian 1.0", b"format binary_big_endian 1.0",
               b"format binary_little_endian 2.0", b"format ascii", b"format nonsense 1.0")  # fmt: skip
PLY_EXTRA_LINES = (b"element face 1000000000000\nproperty list uchar int vertex_indices", b"element extra 3\n"
                   b"property float q", b"comment animus3d name " + b"[" * 5000, b"comment \xe9\xff non-ascii",
                   b"comment animus3d metadata {\"frame\": \"XYZ\"}", b"obj_info 1", b"property float x",
                   b"element vertex 1", b"comment " + b"c" * 100_000)  # fmt: skip


def _split_ply(data: bytes) -> tuple[list[bytes], bytes, bytes] | None:
    """``(header lines, end_header line with its newline, body)`` or None."""
    at = data.find(b"end_header")
    if not data.startswith(b"ply") or at < 0:
        return None
    end = data.find(b"\n", at)
    end = len(data) if end < 0 else end + 1
    lines = data[:at].replace(b"\r\n", b"\n").split(b"\n")
    if lines and lines[-1] == b"":
        lines.pop()
    return lines, data[at:end], data[end:]


def ply_header_mutator(rng: random.Random, data: bytes, donor: bytes | None = None) -> tuple[bytes, str]:
    """Edit one header line: a count, a type, a name, the format, or add, drop or repeat a line."""
    parts = _split_ply(data)
    if parts is None:
        return mutate.generic(rng, data, donor)
    lines, end, body = parts
    index = rng.randrange(1, len(lines)) if len(lines) > 1 else 0
    words = lines[index].split(b" ")
    roll = rng.random()
    note = f"header line {index} {lines[index][:40]!r}: "
    if words[0] == b"element" and len(words) == 3 and roll < 0.6:
        count = int(words[2]) if words[2].isdigit() else 0
        new = rng.choice((0, 1, count - 1, count + 1, 2 * count, 2**31, 2**32 + count, 10**12, -1, "x", 2**64))
        lines[index] = b"element " + words[1] + b" " + str(new).encode()
        note += f"count := {new}"
    elif words[0] == b"property" and roll < 0.6:
        if rng.random() < 0.6:
            new_type = rng.choice(PLY_TYPES).encode()
            lines[index] = b"property " + new_type + b" " + words[-1]
            note += f"type := {new_type!r}"
        else:
            name = rng.choice((b"x", b"opacity", b"rot_0", b"f_dc_0", b"f_rest_44", b"scale_9", b"", b"\xe9"))
            lines[index] = b" ".join(words[:-1] + [name])
            note += f"name := {name!r}"
    elif words[0] == b"format" and roll < 0.6:
        lines[index] = rng.choice(PLY_FORMATS)
        note += f"format := {lines[index]!r}"
    else:
        action = rng.choice(("drop", "dup", "swap", "add"))
        if action == "drop":
            lines.pop(index)
        elif action == "dup":
            lines.insert(index, lines[index])
        elif action == "swap" and len(lines) > 2:
            other = rng.randrange(1, len(lines))
            lines[index], lines[other] = lines[other], lines[index]
        else:
            lines.insert(index + 1, rng.choice(PLY_EXTRA_LINES))
        note += action
    if rng.random() < 0.05:
        end = b""  # no end_header at all
    return b"\n".join(lines) + b"\n" + end + body, note


def ply_ascii_body_mutator(rng: random.Random, data: bytes, donor: bytes | None = None) -> tuple[bytes, str]:
    """In an ASCII PLY's body, overwrite, drop or add a number token, or drop or repeat a row."""
    parts = _split_ply(data)
    if parts is None or b"ascii" not in b"".join(parts[0][:3]):
        return ply_header_mutator(rng, data, donor)
    lines, end, body = parts
    rows = body.split(b"\n")
    r = rng.randrange(len(rows))
    tokens = rows[r].split(b" ")
    roll = rng.random()
    if roll < 0.6:
        t = rng.randrange(len(tokens))
        tokens[t] = rng.choice(mutate.INTERESTING_TEXT)
        rows[r] = b" ".join(tokens)
        note = f"row {r} token {t} := {tokens[t][:20]!r}"
    elif roll < 0.75:
        rows[r] = b" ".join(tokens[:-1] if rng.random() < 0.5 else tokens + [b"1"])
        note = f"row {r}: a token fewer or more"
    elif roll < 0.9:
        rows.pop(r)
        note = f"row {r} dropped"
    else:
        rows.insert(r, rows[r])
        note = f"row {r} repeated"
    return b"\n".join(lines) + b"\n" + end + b"\n".join(rows), f"ascii body {note}"


# ----------------------------------------------------------------------------------------------- USD
_USDA_TOKEN = re.compile(rb"-?\d+(?:\.\d*)?(?:[eE][-+]?\d+)?|[A-Za-z_][\w:]*(?:\[\])?|\"[^\"\n]*\"|[()\[\]{}=,@<>]")
USDA_WORDS = (b"float3[]", b"float[]", b"quatf[]", b"half3[]", b"int[]", b"string", b"token", b"double", b"int",
              b"uniform", b"custom", b"def", b"over", b"class", b"timeSamples", b"dictionary", b"asset", b"None",
              b"prepend", b"references", b"ParticleField3DGaussianSplat", b"Xform", b"Points", b"nan", b"inf",
              b"-inf", b"1e400", b"-1", b"0", b"2147483648", b"1" + b"0" * 400)  # fmt: skip


def usda_mutator(rng: random.Random, data: bytes, donor: bytes | None = None) -> tuple[bytes, str]:
    """Replace, drop or repeat a token of the usda text, or drop or repeat a line."""
    tokens = list(_USDA_TOKEN.finditer(data))
    if not tokens or rng.random() < 0.15:
        lines = data.split(b"\n")
        i = rng.randrange(len(lines))
        if rng.random() < 0.5:
            lines.pop(i)
            return b"\n".join(lines), f"usda line {i} dropped"
        lines.insert(i, lines[i])
        return b"\n".join(lines), f"usda line {i} repeated"
    match = rng.choice(tokens)
    old = match.group()
    roll = rng.random()
    if roll < 0.5:
        new = rng.choice(USDA_WORDS) if rng.random() < 0.5 else rng.choice(mutate.INTERESTING_TEXT)
    elif roll < 0.75:
        new = rng.choice(tokens).group()  # another token of the file: a type, a name, a bracket
    elif roll < 0.9:
        new = b""
    else:
        new = old + b" " + old
    return data[: match.start()] + new + data[
        match.end() :
    ], f"usda token {old[:24]!r} at {match.start()} := {new[:24]!r}"


def usdc_mutator(rng: random.Random, data: bytes, donor: bytes | None = None) -> tuple[bytes, str]:
    """Write an interesting integer at a crate section's start or into its table of contents."""
    if len(data) < 24 or not data.startswith(b"PXR-USDC"):
        return mutate.generic(rng, data, donor)
    toc = struct.unpack_from("<q", data, 16)[0]
    spots = [8, 16]
    if 0 <= toc <= len(data) - 8:
        count = struct.unpack_from("<Q", data, toc)[0]
        spots.append(toc)
        for i in range(min(count, 32)):
            entry = toc + 8 + 32 * i
            if entry + 32 > len(data):
                break
            start, size = struct.unpack_from("<qq", data, entry + 16)
            spots += [entry + 16, entry + 24]
            if 0 <= start < len(data) - 8:
                spots += [start, start + 8, start + 16]
    at = rng.choice(spots)
    if at + 8 > len(data):
        return mutate.generic(rng, data, donor)
    value = rng.choice(mutate.INTERESTING_INTS)
    if rng.random() < 0.3:
        value = struct.unpack_from("<q", data, at)[0] + rng.choice((-1, 1, 8, -8, 2**32))
    return data[:at] + struct.pack("<Q", value % 2**64) + data[at + 8 :], f"usdc int64 at {at} := {value}"


def _aligned_zip(members: list[tuple[str, bytes]]) -> bytes:
    """A stored (uncompressed) zip whose every member's data starts at a multiple of 64, as usdz requires."""
    out = io.BytesIO()
    with warnings.catch_warnings(), zipfile.ZipFile(out, "w", zipfile.ZIP_STORED) as zf:
        warnings.simplefilter("ignore")  # a repeated member's name
        for name, payload in members:
            info = zipfile.ZipInfo(name, date_time=(2020, 1, 1, 0, 0, 0))
            at = out.tell() + 30 + len(name.encode())
            pad = -at % 64
            if 0 < pad < 4:
                pad += 64
            info.extra = struct.pack("<HH", 0x1986, pad - 4) + bytes(pad - 4) if pad else b""
            zf.writestr(info, payload)
    return out.getvalue()


def usdz_mutator(rng: random.Random, data: bytes, donor: bytes | None = None) -> tuple[bytes, str]:
    """Mutate one layer inside the package as its own format, then rebuild the package aligned."""
    try:
        with zipfile.ZipFile(io.BytesIO(data)) as zf:
            members = [(info.filename, zf.read(info)) for info in zf.infolist()]
    except (zipfile.BadZipFile, OSError, ValueError, EOFError, NotImplementedError, KeyError, struct.error):
        return mutate.generic(rng, data, donor)
    if not members:
        return mutate.generic(rng, data, donor)
    i = rng.randrange(len(members))
    name, payload = members[i]
    if rng.random() < 0.1:
        if rng.random() < 0.5:
            members.pop(i)
            note = "removed"
        else:
            members.append((name, payload))
            note = "repeated"
    else:
        payload, note = mutate_file(rng, name, payload)
        members[i] = (name, payload)
    return _aligned_zip(members), f"usdz member {name!r}: {note}"


# ---------------------------------------------------------------------------------------- dispatch
Mutator = Callable[[random.Random, bytes, "bytes | None"], "tuple[bytes, str]"]

STRUCTURED: dict[str, tuple[tuple[Mutator, float], ...]] = {
    ".json": ((json_mutator, 1.0),),
    ".gltf": ((json_mutator, 1.0),),
    ".glb": ((glb_mutator, 1.0),),
    ".safetensors": ((safetensors_mutator, 1.0),),
    ".ply": ((ply_header_mutator, 1.0), (ply_ascii_body_mutator, 1.0)),
    ".usda": ((usda_mutator, 1.0),),
    ".usdc": ((usdc_mutator, 1.0),),
    ".usdz": ((usdz_mutator, 1.0),),
}
"""Suffix -> the format-aware mutators for a file with that suffix (others get only blind ones)."""

STRUCTURED_SHARE = 0.6
"""How often a file that has format-aware mutators gets one (else a blind mutation)."""


def mutate_file(rng: random.Random, name: str, data: bytes, donor: bytes | None = None) -> tuple[bytes, str]:
    """One mutation of the file ``name``: format-aware by its suffix when there is one, else blind."""
    suffix = name[name.rfind(".") :].lower() if "." in name else ""
    table = STRUCTURED.get(suffix)
    if table and rng.random() < STRUCTURED_SHARE:
        return mutate.pick(rng, table)(rng, data, donor)
    return mutate.generic(rng, data, donor)
