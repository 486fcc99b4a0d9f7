"""Snapshots (SPEC §5 sessions): bit-identical continuation, corruption detection, old formats."""

import hashlib
import io
import json

import numpy as np
import pytest

from app.estimation import Estimator
from app.estimation.serialization import FORMAT_VERSION, MAGIC, READABLE_VERSIONS
from tests.factories import plate_model

PLATE = plate_model()
DATA = [(100.0 * k, 0.01 + 0.0003 * k + 0.00002 * k * k) for k in range(1, 11)]


@pytest.mark.parametrize("method", ["pf", "pf_mh", "pf_upi", "coupling_aware", "resample_move"])
@pytest.mark.parametrize("resampler", ["systematic", "metropolis"])
def test_restored_estimator_continues_bit_for_bit(method, resampler):
    est = Estimator.create(PLATE, {"method": method, "resampler": resampler}, n_particles=300, seed=11)
    for c, y in DATA[:5]:
        est.update(c, y)
    copy = Estimator.from_bytes(est.to_bytes())
    assert copy.state() == est.state()
    for c, y in DATA[5:]:
        est.update(c, y)
        copy.update(c, y)
        assert copy.state() == est.state()
        assert copy.rul(mode="stochastic") == est.rul(mode="stochastic")
    for key in ("a", "log10_c", "m", "logw", "window"):
        assert np.array_equal(getattr(copy.cloud, key), getattr(est.cloud, key))
    for key, arr in est.cloud.extras.items():
        assert np.array_equal(copy.cloud.extras[key], arr)


def test_fresh_estimator_round_trip():
    est = Estimator.create(PLATE, n_particles=50, seed=1)
    copy = Estimator.from_bytes(est.to_bytes())
    assert copy.state() == est.state()
    est.update(0, 0.0101)
    copy.update(0, 0.0101)
    assert copy.state() == est.state()


def test_corrupted_foreign_and_wrong_version_blobs_are_rejected():
    blob = Estimator.create(PLATE, n_particles=50, seed=1).to_bytes()
    assert blob.startswith(MAGIC)
    flipped = bytearray(blob)
    flipped[-20] ^= 0xFF
    with pytest.raises(ValueError, match="checksum"):
        Estimator.from_bytes(bytes(flipped))
    wrong = bytearray(blob)
    wrong[len(MAGIC) : len(MAGIC) + 2] = (max(READABLE_VERSIONS) + 1).to_bytes(2, "big")
    with pytest.raises(ValueError, match="version"):
        Estimator.from_bytes(bytes(wrong))
    with pytest.raises(ValueError, match="magic"):
        Estimator.from_bytes(b"PK\x03\x04" + blob[4:])
    with pytest.raises(ValueError):
        Estimator.from_bytes(blob[:10])


def _signed(version: int, payload: bytes) -> bytes:
    return MAGIC + version.to_bytes(2, "big") + hashlib.sha256(payload).digest() + payload


def _format_2(est: Estimator) -> bytes:
    """A snapshot as format 2 wrote it: an .npz of the arrays with the JSON meta as uint8."""
    c = est.cloud
    meta = {"model": est.model_cfg.model_dump(mode="json"), "estimator": est.estimator_cfg.model_dump(mode="json"),
            "n_particles": c.n, "disturbance_scale": est.disturbance_scale, "seed": est.seed,
            "cycles": c.cycles, "updates": c.updates, "ess": c.ess,
            "predicted": None if c.predicted is None else list(c.predicted),
            "rng": c.rng.bit_generator.state, "extras": sorted(c.extras),
            "method_arrays": sorted(est.method.state_arrays())}
    arrays = {"meta": np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8), "a": c.a,
              "log10_c": c.log10_c, "m": c.m, "logw": c.logw, "window": c.window}
    arrays.update({f"extra_{k}": v for k, v in c.extras.items()})
    arrays.update({f"method_{k}": v for k, v in est.method.state_arrays().items()})
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return _signed(2, buf.getvalue())


@pytest.mark.parametrize("method", ["pf", "coupling_aware", "resample_move"])
def test_sessions_stored_in_format_2_still_load_and_continue_bit_for_bit(method):
    est = Estimator.create(PLATE, {"method": method}, n_particles=300, seed=5)
    for c, y in DATA[:5]:
        est.update(c, y)
    old = Estimator.from_bytes(_format_2(est))
    assert old.state() == est.state()
    for c, y in DATA[5:]:
        est.update(c, y)
        old.update(c, y)
    assert old.state() == est.state()
    assert old.to_bytes() == est.to_bytes()  # and it is written back in the current format


def test_format_3_is_a_length_prefixed_json_header_then_raw_float64_arrays():
    est = Estimator.create(PLATE, {"method": "pf_upi"}, n_particles=40, seed=2)
    est.update(100.0, 0.0102)
    blob = est.to_bytes()
    assert int.from_bytes(blob[len(MAGIC):len(MAGIC) + 2], "big") == FORMAT_VERSION == 3
    payload = blob[len(MAGIC) + 34:]
    size = int.from_bytes(payload[:4], "big")
    meta = json.loads(payload[4:4 + size])
    names = [name for name, _ in meta["arrays"]]
    assert names[:5] == ["a", "log10_c", "m", "logw", "window"] and "extra_u" in names
    assert np.array_equal(np.frombuffer(payload[4 + size:4 + size + 40 * 8], dtype="<f8"), est.cloud.a)
    assert len(payload) == 4 + size + 8 * sum(int(np.prod(shape)) for _, shape in meta["arrays"])


def test_malformed_format_3_payloads_with_valid_checksums_are_rejected():
    blob = Estimator.create(PLATE, n_particles=30, seed=3).to_bytes()
    payload = blob[len(MAGIC) + 34:]
    size = int.from_bytes(payload[:4], "big")
    meta = json.loads(payload[4:4 + size])
    cases = {
        "metadata runs past the end": (10 ** 6).to_bytes(4, "big") + payload[4:],
        "trailing bytes": payload + b"\0" * 8,
        "runs past the end": payload[:-8],
    }
    grown = dict(meta, arrays=[[name, [shape[0] + 1] if shape else shape] for name, shape in meta["arrays"]])
    grown_bytes = json.dumps(grown).encode()
    cases["past the end"] = len(grown_bytes).to_bytes(4, "big") + grown_bytes + payload[4 + size:]
    for message, bad in cases.items():
        with pytest.raises(ValueError, match=message):
            Estimator.from_bytes(_signed(3, bad))
    with pytest.raises(ValueError, match="malformed"):
        Estimator.from_bytes(_signed(3, b"\0\0"))


@pytest.mark.parametrize("method", ["pf", "coupling_aware", "resample_move"])
def test_a_detached_snapshot_with_its_parameters_continues_bit_for_bit(method):
    est = Estimator.create(PLATE, {"method": method}, n_particles=300, seed=5)
    for c, y in DATA[:5]:
        est.update(c, y)
    state, parameters = est.to_bytes(detach_parameters=True), est.parameters_bytes()
    whole = est.to_bytes()
    assert int.from_bytes(state[len(MAGIC):len(MAGIC) + 2], "big") == 4
    # the parameters are left out: two arrays of N float64 fewer, and in the parameter snapshot
    assert len(whole) - len(state) >= 2 * 300 * 8 - 200 and len(parameters) > 2 * 300 * 8
    copy = Estimator.from_bytes(state, parameters)
    assert copy.state() == est.state()
    assert copy.to_bytes() == whole
    for c, y in DATA[5:]:
        est.update(c, y)
        copy.update(c, y)
    assert copy.state() == est.state() and copy.to_bytes() == est.to_bytes()


def test_the_parameter_snapshot_is_the_same_object_until_the_parameters_change():
    est = Estimator.create(PLATE, {"method": "pf"}, n_particles=300, seed=5)
    seen = [est.parameters_bytes()]
    changed = 0
    for c, y in DATA:
        before = (est.cloud.log10_c.copy(), est.cloud.m.copy())
        est.update(c, y)
        now = est.parameters_bytes()
        same_values = np.array_equal(before[0], est.cloud.log10_c) and np.array_equal(before[1], est.cloud.m)
        assert (now is seen[-1]) == same_values, "a changed parameter kept the old snapshot, or the reverse"
        changed += not same_values
        seen.append(now)
    assert 0 < changed < len(DATA), "the series never (or always) changed the parameters"
    # a restored session hands back the very snapshot it was given until its parameters change
    copy = Estimator.from_bytes(est.to_bytes(detach_parameters=True), seen[-1])
    assert copy.parameters_bytes() is seen[-1]


def test_a_detached_snapshot_rejects_missing_foreign_or_corrupt_parameters():
    est = Estimator.create(PLATE, {"method": "pf"}, n_particles=50, seed=1)
    est.update(100.0, 0.0102)
    state, parameters = est.to_bytes(detach_parameters=True), est.parameters_bytes()
    other = Estimator.create(PLATE, {"method": "pf"}, n_particles=50, seed=2).parameters_bytes()
    with pytest.raises(ValueError, match="parameter snapshot too"):
        Estimator.from_bytes(state)
    with pytest.raises(ValueError, match="not the one"):
        Estimator.from_bytes(state, other)
    flipped = bytearray(parameters)
    flipped[-3] ^= 0x01
    with pytest.raises(ValueError, match="checksum"):
        Estimator.from_bytes(state, bytes(flipped))
    with pytest.raises(ValueError, match="magic"):
        Estimator.from_bytes(state, state)
    # a snapshot that holds its parameters ignores the argument
    assert Estimator.from_bytes(est.to_bytes(), other).state() == est.state()
