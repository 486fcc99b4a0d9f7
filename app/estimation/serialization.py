"""Binary snapshots of an estimator session (SPEC §5 sessions).

A snapshot lets the service store the particle state with each applied batch
and resume it bit for bit after a restart.  Layout::

    MAGIC (8 bytes) | format version (uint16, big-endian) | sha256(payload) (32 bytes) | payload

Format 3 (written): the payload is ``len(meta)`` (uint32, big-endian), then
``meta``, UTF-8 JSON holding both configurations, the seed, the counters, the
last predicted crack, the bit-generator state (128-bit integers survive JSON
exactly) and the name and shape of every array, then those arrays' raw
little-endian float64 bytes one after another: the particles, log-weights,
method extras (per-particle disturbance, path statistics), EM statistics and
the WOA measurement window.  Nothing in it is code, and writing it is a few
memory copies (a zip archive cost about as much as a filter update).

Format 4 (written on request): format 3 without the static parameters log10 C
and m, whose arrays live in a separate *parameter snapshot*
(:func:`dump_parameters`) that ``meta["parameters_sha256"]`` names by its
checksum; :func:`load_estimator` takes it as its second argument and rejects
any other. Between resamplings the parameters do not change (every change
assigns new arrays), so a store can write them only when they do and the
rest (crack, weights, method state), about half the bytes, at every update.
A parameter snapshot is ``PARAMETERS_MAGIC | version (uint16) | sha256(payload)
| payload``, the payload N (uint32, big-endian) and then the raw little-endian
float64 bytes of log10 C and of m.

Format 2 (still read, for sessions stored before format 3): the same content
as an uncompressed numpy ``.npz`` archive, loaded with ``allow_pickle=False``,
with ``meta`` as a uint8 array.

A wrong magic, an unknown version, a checksum mismatch or a malformed payload
raise ``ValueError``.

This module is a codec of plain data: :func:`encode` turns a snapshot — a JSON-able
``meta`` dict and named float64 arrays, as :meth:`Estimator.snapshot` makes them — into
bytes, and :func:`decode` gives them back; it knows nothing of the estimator.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import struct
import zipfile
from collections.abc import Mapping
from typing import Any

import numpy as np

MAGIC = b"RSNCPF\x00\x01"
FORMAT_VERSION = 3
#: The format of a snapshot that leaves the parameters to a parameter snapshot.
DETACHED_FORMAT_VERSION = 4
#: Formats :func:`load_estimator` reads.
READABLE_VERSIONS = (2, 3, 4)
PARAMETERS_MAGIC = b"RSNCPP\x00\x01"  # as long as MAGIC: one header layout for both
PARAMETERS_FORMAT_VERSION = 1
#: The arrays a format 4 snapshot leaves to the parameter snapshot, in its order.
DETACHED_ARRAYS = ("log10_c", "m")
_HEADER = struct.Struct(">H32s")
_META_LENGTH = struct.Struct(">I")
_COUNT = struct.Struct(">I")
_FLOAT = np.dtype("<f8")


def _raw(values: np.ndarray) -> bytes:
    return np.ascontiguousarray(values, dtype=_FLOAT).tobytes()


def _signed(magic: bytes, version: int, payload: bytes) -> bytes:
    return magic + _HEADER.pack(version, hashlib.sha256(payload).digest()) + payload


def encode_parameters(log10_c: np.ndarray, m: np.ndarray) -> bytes:
    """The parameter snapshot of log10 C and m (the arrays a format 4 snapshot leaves out)."""
    return _signed(PARAMETERS_MAGIC, PARAMETERS_FORMAT_VERSION,
                   _COUNT.pack(int(np.shape(log10_c)[0])) + _raw(log10_c) + _raw(m))


def snapshot_digest(blob: bytes) -> str:
    """The SHA-256 (hex) a snapshot carries in its header; a format 4 snapshot names its
    parameter snapshot by it. Read, not verified: loading verifies."""
    return blob[len(MAGIC) + 2 : len(MAGIC) + _HEADER.size].hex()


def _open(blob: bytes, magic: bytes, versions: tuple[int, ...], what: str) -> tuple[int, bytes, bytes]:
    """(version, checksum, payload) of a signed blob; ValueError if foreign, unknown or corrupt."""
    if not isinstance(blob, (bytes, bytearray, memoryview)):
        raise TypeError(f"{what} must be bytes")
    blob = bytes(blob)
    head = len(magic) + _HEADER.size
    if len(blob) < head or blob[: len(magic)] != magic:
        raise ValueError(f"not an {what} (bad magic header)")
    version, digest = _HEADER.unpack(blob[len(magic) : head])
    if version not in versions:
        raise ValueError(f"unsupported {what} format version {version} "
                         f"(readable: {', '.join(map(str, versions))})")
    payload = blob[head:]
    if hashlib.sha256(payload).digest() != digest:
        raise ValueError(f"{what} checksum mismatch (corrupted data)")
    return version, digest, payload


def _read_parameters(blob: bytes, expected_digest: str) -> dict[str, np.ndarray]:
    _, digest, payload = _open(blob, PARAMETERS_MAGIC, (PARAMETERS_FORMAT_VERSION,), "estimator parameter snapshot")
    if digest.hex() != expected_digest:
        raise ValueError("the parameter snapshot is not the one the estimator snapshot refers to")
    (n,) = _COUNT.unpack_from(payload)
    if len(payload) != _COUNT.size + 2 * n * _FLOAT.itemsize:
        raise ValueError("malformed estimator parameter snapshot: wrong length")
    return {name: np.frombuffer(payload, dtype=_FLOAT, count=n, offset=_COUNT.size + i * n * _FLOAT.itemsize)
            for i, name in enumerate(DETACHED_ARRAYS)}


def encode(meta: Mapping[str, Any], arrays: Mapping[str, np.ndarray], parameters: bytes | None = None) -> bytes:
    """A signed snapshot of ``meta`` and ``arrays``: format 3, or format 4 naming ``parameters``.

    With ``parameters`` (an :func:`encode_parameters` blob) log10 C and m are left out of the
    payload and ``meta`` gains ``parameters_sha256``, the checksum it is loaded back with.
    """
    meta = dict(meta)
    arrays = dict(arrays)
    version = FORMAT_VERSION
    if parameters is not None:
        version = DETACHED_FORMAT_VERSION
        meta["parameters_sha256"] = snapshot_digest(parameters)
        for name in DETACHED_ARRAYS:
            arrays.pop(name, None)
    meta["arrays"] = [[name, list(np.shape(v))] for name, v in arrays.items()]
    meta_bytes = json.dumps(meta).encode("utf-8")
    parts = [_META_LENGTH.pack(len(meta_bytes)), meta_bytes]
    parts += [_raw(v) for v in arrays.values()]
    return _signed(MAGIC, version, b"".join(parts))


def _read_v3(payload: bytes) -> tuple[dict, dict[str, np.ndarray]]:
    (size,) = _META_LENGTH.unpack_from(payload)
    start = _META_LENGTH.size + size
    if start > len(payload):
        raise ValueError("malformed estimator snapshot: metadata runs past the end")
    meta = json.loads(payload[_META_LENGTH.size : start].decode("utf-8"))
    arrays: dict[str, np.ndarray] = {}
    for name, shape in meta["arrays"]:
        shape = tuple(int(d) for d in shape)
        count = math.prod(shape)
        end = start + count * _FLOAT.itemsize
        if min(shape, default=0) < 0 or end > len(payload):
            raise ValueError(f"malformed estimator snapshot: array {name!r} runs past the end")
        arrays[str(name)] = np.frombuffer(payload, dtype=_FLOAT, count=count, offset=start).reshape(shape)
        start = end
    if start != len(payload):
        raise ValueError("malformed estimator snapshot: trailing bytes")
    return meta, arrays


def _read_v2(payload: bytes) -> tuple[dict, dict[str, np.ndarray]]:
    with np.load(io.BytesIO(payload), allow_pickle=False) as npz:
        arrays = {k: npz[k] for k in npz.files}
    meta = json.loads(arrays.pop("meta").tobytes().decode("utf-8"))
    return meta, arrays


def decode(blob: bytes, parameters: bytes | None = None) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """(meta, arrays) of an :func:`encode` blob (formats 2 to 4); ValueError if corrupt or foreign.

    A format 4 snapshot needs the parameter snapshot it names (``parameters``), whose log10 C
    and m join the arrays; a snapshot that holds its parameters ignores the argument.
    ``meta["detached"]`` says which it was.
    """
    version, _, payload = _open(blob, MAGIC, READABLE_VERSIONS, "estimator snapshot")
    try:
        meta, arrays = _read_v2(payload) if version == 2 else _read_v3(payload)
        detached = version == DETACHED_FORMAT_VERSION
        if detached:
            if parameters is None:
                raise ValueError("the snapshot keeps its parameters apart: give the parameter snapshot too")
            arrays.update(_read_parameters(parameters, str(meta.get("parameters_sha256"))))
    except ValueError:
        raise
    except (KeyError, TypeError, OSError, struct.error, zipfile.BadZipFile, json.JSONDecodeError,
            UnicodeDecodeError) as exc:
        raise ValueError(f"malformed estimator snapshot: {exc}") from exc
    meta["detached"] = detached
    return meta, arrays
