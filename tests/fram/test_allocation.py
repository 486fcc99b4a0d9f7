"""Coupling-aware particle allocation and disturbance scales (SPEC §2.4)."""

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from app.fram.allocation import N_MIN_PARTICLES, allocate_particles, disturbance_scales

CL = {"a": 0.3, "b": 1 / 30, "c": 1 / 30, "d": 0.0}


def test_constant() -> None:
    assert N_MIN_PARTICLES == 100


def test_largest_remainder_with_tie() -> None:
    # rest = 1000 - 300 = 700 split 9:1:1 -> quotas 572.73, 63.64, 63.64; floors sum 698,
    # the 2 left go to a (.73) and then b (tie with c, b listed first).
    assert allocate_particles(1000, ["a", "b", "c"], CL) == {"a": 673, "b": 164, "c": 163}
    # same request listing c first: the tie now goes to c.
    assert allocate_particles(1000, ["c", "b", "a"], CL) == {"c": 164, "b": 163, "a": 673}


def test_even_split_when_all_uncoupled() -> None:
    # rest 2 over 3 units: quotas 2/3 each, ties to the first two.
    assert allocate_particles(302, ["d", "e", "f"], {"d": 0, "e": 0, "f": 0}) == {"d": 101, "e": 101, "f": 100}


def test_exact_budget_and_custom_minimum() -> None:
    assert allocate_particles(200, ["a", "d"], CL) == {"a": 100, "d": 100}
    # n_min = 10, rest = 80, a:d = 0.3:0 -> all 80 to a.
    assert allocate_particles(100, ["a", "d"], CL, n_min=10) == {"a": 90, "d": 10}


def test_allocation_errors() -> None:
    with pytest.raises(ValueError, match="below"):
        allocate_particles(299, ["a", "b", "c"], CL)
    with pytest.raises(ValueError, match="unknown"):
        allocate_particles(1000, ["a", "zz"], CL)
    with pytest.raises(ValueError, match="twice"):
        allocate_particles(1000, ["a", "a"], CL)
    with pytest.raises(ValueError, match="at least one"):
        allocate_particles(1000, [], CL)
    with pytest.raises(ValueError, match="non-negative"):
        allocate_particles(1000, ["x"], {"x": -1.0})
    with pytest.raises(TypeError):
        allocate_particles(1000.0, ["a"], CL)  # type: ignore[arg-type]
    with pytest.raises(TypeError):
        allocate_particles(1000, "a", CL)


def test_disturbance_scales() -> None:
    assert disturbance_scales(0.1, ["a", "b", "d"], CL) == pytest.approx({"a": 0.1, "b": 0.1 / 9, "d": 0.0})
    assert disturbance_scales(0.1, ["d"], CL) == {"d": 0.0}
    with pytest.raises(ValueError):
        disturbance_scales(-0.1, ["a"], CL)
    with pytest.raises(ValueError):
        disturbance_scales(0.1, ["zz"], CL)


@settings(max_examples=200, deadline=None, derandomize=True)
@given(
    losses=st.lists(st.floats(min_value=0, max_value=1e3, allow_nan=False), min_size=1, max_size=8),
    extra=st.integers(min_value=0, max_value=100_000),
    n_min=st.integers(min_value=0, max_value=200),
)
def test_allocation_properties(losses: list[float], extra: int, n_min: int) -> None:
    units = [f"u{k}" for k in range(len(losses))]
    cl = dict(zip(units, losses, strict=True))
    budget = len(units) * n_min + extra
    out = allocate_particles(budget, units, cl, n_min=n_min)
    assert list(out) == units
    assert sum(out.values()) == budget
    assert all(v >= n_min for v in out.values())
    total = sum(losses)
    for u in units:  # each count is within one particle of its exact share
        share = extra * cl[u] / total if total > 0 else extra / len(units)
        assert abs(out[u] - n_min - share) < 1 + 1e-6
