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

Format 2 (still read, for sessions stored before format 3): the same content
as an uncompressed numpy ``.npz`` archive, loaded with ``allow_pickle=False``,
with ``meta`` as a uint8 array.

A wrong magic, an unknown version, a checksum mismatch or a malformed payload
raise ``ValueError``.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import struct
import zipfile
from typing import TYPE_CHECKING

import numpy as np

from app.estimation.config import EstimatorConfig, ModelConfig

if TYPE_CHECKING:
    from app.estimation.estimator import Estimator

MAGIC = b"RSNCPF\x00\x01"
FORMAT_VERSION = 3
#: Formats :func:`load_estimator` reads.
READABLE_VERSIONS = (2, 3)
_HEADER = struct.Struct(">H32s")
_META_LENGTH = struct.Struct(">I")
_FLOAT = np.dtype("<f8")


def _arrays(est: "Estimator") -> dict[str, np.ndarray]:
    c = est.cloud
    arrays = {"a": c.a, "log10_c": c.log10_c, "m": c.m, "logw": c.logw, "window": c.window}
    arrays.update({f"extra_{k}": v for k, v in c.extras.items()})
    arrays.update({f"method_{k}": v for k, v in est.method.state_arrays().items()})
    return arrays


def dump_estimator(est: "Estimator") -> bytes:
    """Serialise ``est`` into a checksummed snapshot (format 3)."""
    c = est.cloud
    arrays = _arrays(est)
    meta = {
        "model": est.model_cfg.model_dump(mode="json"),
        "estimator": est.estimator_cfg.model_dump(mode="json"),
        "n_particles": c.n,
        "disturbance_scale": est.disturbance_scale,
        "seed": est.seed,
        "cycles": c.cycles,
        "updates": c.updates,
        "ess": c.ess,
        "predicted": None if c.predicted is None else list(c.predicted),
        "rng": c.rng.bit_generator.state,
        "extras": sorted(c.extras),
        "method_arrays": sorted(est.method.state_arrays()),
        "arrays": [[name, list(np.shape(v))] for name, v in arrays.items()],
    }
    meta_bytes = json.dumps(meta).encode("utf-8")
    parts = [_META_LENGTH.pack(len(meta_bytes)), meta_bytes]
    parts += [np.ascontiguousarray(v, dtype=_FLOAT).tobytes() for v in arrays.values()]
    payload = b"".join(parts)
    return MAGIC + _HEADER.pack(FORMAT_VERSION, hashlib.sha256(payload).digest()) + payload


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


def load_estimator(blob: bytes) -> "Estimator":
    """Rebuild an :class:`Estimator` from :func:`dump_estimator` output."""
    from app.estimation.estimator import Estimator

    if not isinstance(blob, (bytes, bytearray, memoryview)):
        raise TypeError("snapshot must be bytes")
    blob = bytes(blob)
    head = len(MAGIC) + _HEADER.size
    if len(blob) < head or blob[: len(MAGIC)] != MAGIC:
        raise ValueError("not an estimator snapshot (bad magic header)")
    version, digest = _HEADER.unpack(blob[len(MAGIC) : head])
    if version not in READABLE_VERSIONS:
        raise ValueError(f"unsupported snapshot format version {version} "
                         f"(readable: {', '.join(map(str, READABLE_VERSIONS))})")
    payload = blob[head:]
    if hashlib.sha256(payload).digest() != digest:
        raise ValueError("snapshot checksum mismatch (corrupted data)")
    try:
        meta, arrays = _read_v3(payload) if version == 3 else _read_v2(payload)
        model_cfg = ModelConfig.model_validate(meta["model"])
        est_cfg = EstimatorConfig.model_validate(meta["estimator"])
        n = int(meta["n_particles"])
        particles = {k: np.array(arrays[k], dtype=float) for k in ("a", "log10_c", "m")}
        if any(v.shape != (n,) for v in particles.values()) or arrays["logw"].shape != (n,):
            raise ValueError("particle arrays do not match n_particles")
        est = Estimator(model_cfg, est_cfg, n, float(meta["disturbance_scale"]), int(meta["seed"]), particles)
        c = est.cloud
        c.logw = np.array(arrays["logw"], dtype=float)
        c.window = np.array(arrays["window"], dtype=float).reshape(-1, 3)
        c.extras = {k: np.array(arrays[f"extra_{k}"], dtype=float) for k in meta["extras"]}
        est.method.load_state_arrays({k: np.array(arrays[f"method_{k}"], dtype=float) for k in meta["method_arrays"]})
        c.cycles = float(meta["cycles"])
        c.updates = int(meta["updates"])
        c.ess = float(meta["ess"])
        c.predicted = None if meta["predicted"] is None else (float(meta["predicted"][0]), float(meta["predicted"][1]))
        c.rng.bit_generator.state = meta["rng"]
    except ValueError:
        raise
    except (KeyError, TypeError, OSError, struct.error, zipfile.BadZipFile, json.JSONDecodeError,
            UnicodeDecodeError) as exc:
        raise ValueError(f"malformed estimator snapshot: {exc}") from exc
    return est
