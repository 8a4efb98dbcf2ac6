"""The C encoder of the run log (cosim/c/json_rows.c) against the Python reference, byte for byte."""

from __future__ import annotations

import ctypes
import math

import numpy as np
import pytest

import cosim.run_data as rd
from cosim.kernel import build_error, load_kernel
from cosim.run_data import TOPICS, RunData, _num_or_null

KERNEL = load_kernel()
needs_kernel = pytest.mark.skipif(KERNEL is None, reason=f"no kernel: {build_error()}")


def _powers_and_neighbours() -> list[float]:
    out = []
    for k in range(-330, 309):
        p = float(f"1e{k}")
        out += [p, math.nextafter(p, 0.0), math.nextafter(p, math.inf)]
    return out


EDGES = [
    0.0, -0.0, 5e-324, -5e-324, 1e-323, 2.2250738585072014e-308, 2.225073858507201e-308, 1e-310, 1e-300, 1e300,
    1.7976931348623157e308, 0.5e-4, 1e-4, 1e-5, 9.99999999995e-5, 9.999999999e-5, 0.00009999999999949999,
    9.9999999995, 9.99999999949999, 9.99999999950001, 123456789.05, 1234567890.5, 1234567891.5, 9999999999.5,
    999999999.95, 999999999.5, 1e9, 1e10, 1e16, 1e22, 1e23, 2.0**53, 2.0**63, 2.0**64, 0.1, 0.2, 0.3, 1 / 3,
    2 / 3, 1.0, 2.0, 3.0, 10.0, 100.0, 123456.0, 1e-35, 1e-36, 1e53, 1e54, 0.125, 1.5, 2.5, 7.669903939428206e-4,
    math.pi, math.e, float("nan"), float("inf"), float("-inf"), *_powers_and_neighbours(),
]
EDGES += [-x for x in EDGES]


def _random_values(n: int, seed: int = 0) -> np.ndarray:
    """Numbers of every kind: any bit pattern, uniform over decades, few-digit decimals, exact ties."""
    rng = np.random.default_rng(seed)
    bits = rng.integers(0, 2**63, n, dtype=np.int64).view(np.float64)
    decades = rng.random(n) * 10.0 ** rng.integers(-40, 40, n)
    decimals = rng.integers(-10**10, 10**10, n) / 10.0 ** rng.integers(0, 25, n)
    ties = (rng.integers(10**9, 10**10, n) + 0.5) * 10.0 ** rng.integers(-12, 12, n)  # xxxxxxxxxx.5 e k
    quantised = rng.integers(-10**6, 10**6, n) * 7.669903939428206e-4
    subnormal = rng.integers(1, 2**52, n, dtype=np.int64).view(np.float64)
    vals = np.concatenate([bits, decades, decimals, ties, quantised, subnormal])
    return np.where(rng.random(vals.size) < 0.5, -vals, vals)  # a sign flip, no arithmetic on NaN


def _c_numbers(values) -> list[str]:
    """One value per row through json_rows (a single number column, rows separated by newlines)."""
    v = np.ascontiguousarray(values, dtype=np.float64)
    lits = (ctypes.c_char_p * 2)(b"", b"")
    kinds = (ctypes.c_int * 1)(0)
    out = np.empty(v.size * 32 + 1, dtype=np.uint8)
    size = KERNEL.lib.json_rows(v.ctypes.data, v.size, 1, kinds, lits, None, 0, 10, 0, out.ctypes.data, out.size,
                                None)
    assert size >= 0
    return out[:size - 1].tobytes().decode().split("\n")


@needs_kernel
def test_edge_numbers_match_python_format():
    got = _c_numbers(EDGES)
    want = [_num_or_null(x) for x in EDGES]
    bad = [(x, g, w) for x, g, w in zip(EDGES, got, want, strict=True) if g != w]
    assert not bad, bad[:10]


@needs_kernel
def test_json_number_single_values():
    buf = ctypes.create_string_buffer(32)
    for x in EDGES[:80]:
        n = KERNEL.lib.json_number(x, buf)
        assert buf.raw[:n].decode() == _num_or_null(x), x


@needs_kernel
def test_random_numbers_match_python_format():
    vals = _random_values(100_000)
    got = _c_numbers(vals)
    want = [_num_or_null(x) for x in vals.tolist()]
    bad = [(x, g, w) for x, g, w in zip(vals.tolist(), got, want, strict=True) if g != w]
    assert not bad, bad[:10]


def _synthetic(rows: int, seed: int = 1) -> RunData:
    """Every column of every topic filled with edge and random values, random identifiability and modes."""
    rng = np.random.default_rng(seed)
    pool = np.concatenate([np.array(EDGES), _random_values(2000, seed)])
    data = RunData.allocate(rows, 2)
    data["t"] = np.arange(rows) * 1e-3
    for key, col in data.items():
        if key == "t":
            continue
        if col.dtype == np.float64:
            col[...] = rng.choice(pool, col.shape)
        elif col.dtype == np.int32:
            col[...] = rng.choice(np.array([0, 1, 2, -1, 7, 2**31 - 1, -2**31], dtype=np.int32), col.shape)
        else:
            col[...] = rng.random(col.shape) < 0.5
    data["command.mode"][:] = rng.integers(0, 3, rows)
    return data


@needs_kernel
@pytest.mark.parametrize("topic", TOPICS, ids=lambda t: t.name)
def test_synthetic_rows_match_reference(topic):
    data = _synthetic(3000)
    for start, stop in [(0, 3000), (0, 1), (17, 1017), (2999, 3000)]:
        assert data.encode(topic, start, stop) == data.encode_reference(topic, start, stop)


@pytest.fixture(scope="module")
def paper_run():
    from cosim.master import simulate
    from cosim.scenario import load_scenario

    data, _ = simulate(load_scenario("paper"), stop_time=2.0)
    return data


@pytest.mark.parametrize("topic", TOPICS, ids=lambda t: t.name)
def test_real_run_every_topic_matches_reference(paper_run, topic):
    n = paper_run.rows
    for start in range(0, n, 1000):
        stop = min(n, start + 1000)
        ref = paper_run.encode_reference(topic, start, stop)
        assert paper_run.encode(topic, start, stop) == ref
        records, ends = paper_run.encode_records(topic, start, stop, 31)
        assert records.tobytes() == b"".join(b"\0" * 31 + m for m in ref)
        assert ends.tolist() == np.cumsum([31 + len(m) for m in ref]).tolist()
    assert paper_run.encode(topic, 5, 5) == [] == paper_run.encode_reference(topic, 5, 5)
    assert paper_run.encode(topic, n + 5, n + 9) == [] == paper_run.encode_reference(topic, n + 5, n + 9)
    assert paper_run.encode_records(topic, n + 5, n + 9, 31)[0].size == 0


def test_without_kernel_the_reference_encodes(paper_run, monkeypatch):
    monkeypatch.setitem(rd._PLANS, "lib", None)
    for topic in TOPICS:
        assert paper_run.encode(topic, 0, 300) == paper_run.encode_reference(topic, 0, 300)


@needs_kernel
def test_small_buffer_is_retried_larger(paper_run, monkeypatch):
    topic = TOPICS[3]
    plan = rd._Plan(topic, paper_run.joints)
    plan.row_bound = 3  # json_rows reports -1 until the doubled capacity holds a row bound per row
    monkeypatch.setitem(rd._PLANS, (topic.name, paper_run.joints), (topic, plan))
    assert paper_run.encode(topic, 0, 500) == paper_run.encode_reference(topic, 0, 500)


@needs_kernel
def test_capacity_too_small_returns_minus_one():
    v = np.array([1.5, 2.5])
    lits = (ctypes.c_char_p * 2)(b"{", b"}")
    kinds = (ctypes.c_int * 1)(0)
    out = np.empty(8, dtype=np.uint8)
    assert KERNEL.lib.json_rows(v.ctypes.data, 2, 1, kinds, lits, None, 0, -1, 0, out.ctypes.data, 8, None) == -1


@needs_kernel
def test_mode_out_of_range_falls_back_to_reference():
    data = _synthetic(50)
    data["command.mode"][[3, 10]] = [-1, 5]  # the reference indexes MODE_NAMES (-1 -> "hybrid") or raises
    topic = next(t for t in TOPICS if t.short == "command")
    with pytest.raises(IndexError):
        data.encode_reference(topic, 0, 50)
    with pytest.raises(IndexError):
        data.encode(topic, 0, 50)
    assert data.encode(topic, 0, 5) == data.encode_reference(topic, 0, 5)
