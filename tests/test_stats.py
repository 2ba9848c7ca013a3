"""Timing statistics: HDR-style histograms accurate to 1 %, and the folding of raw scan stamps."""
from __future__ import annotations

import numpy as np
import pytest

from hilsplc.scan.timing import CHUNK, NBUCKETS, RunTiming, ScanStamps, Stat, bucket_middle, bucket_of


def exact(xs, q):
    return float(np.quantile(np.maximum(xs, 0), q, method="inverted_cdf"))


@pytest.mark.parametrize("dist", ["lognormal", "uniform", "bimodal", "constant", "tiny"])
def test_percentiles_within_half_a_percent_of_the_exact_order_statistic(dist):
    rng = np.random.default_rng(3)
    xs = {"lognormal": rng.lognormal(9, 1.2, 20000),            # ~10 us in ns, long tail
          "uniform": rng.uniform(99_000, 101_000, 20000),        # a 100 us period with 1 % jitter
          "bimodal": np.r_[rng.normal(2e4, 50, 15000), rng.normal(1e6, 1e3, 5000)],
          "constant": np.full(1000, 123456.0),
          "tiny": rng.integers(0, 300, 5000)}[dist].astype(np.int64)
    st = Stat()
    st.add_many(xs[: len(xs) // 2])
    st.add_many(xs[len(xs) // 2:])
    for q in (0.01, 0.5, 0.9, 0.99, 0.999, 1.0):
        want, got = exact(xs, q), st.percentile(q)
        assert abs(got - want) <= 0.004 * want + 0.5, (q, want, got)
    assert (st.count, st.total, st.min, st.max) == (len(xs), int(xs.sum()), int(xs.min()), int(xs.max()))


def test_p50_and_p99_of_a_jittery_period_are_told_apart():
    # the old 16-per-octave layout reported the same p50 and p99 for a 0.5 % spread
    xs = np.random.default_rng(1).normal(1_000_000, 2_000, 10000).astype(np.int64)
    st = Stat()
    st.add_many(xs)
    p50, p99 = st.percentile(0.5), st.percentile(0.99)
    assert p99 > p50
    assert p50 == pytest.approx(exact(xs, 0.5), rel=0.004) and p99 == pytest.approx(exact(xs, 0.99), rel=0.004)


def test_zero_negative_and_huge_values():
    st = Stat()
    assert st.summary() == {"count": 0}
    for x in (0, 0, -5, 7, 3600 * 10**9):  # -5: a clock that stepped back counts as 0
        st.add(x)
    assert st.count == 5 and st.min == 0 and st.max == 3600 * 10**9
    assert st.percentile(0.5) == 0.0 and st.percentile(0.8) == 7.0
    assert st.percentile(1.0) == pytest.approx(3600e9, rel=0.004)
    for x in (127, 128, 129, 255, 256, 1000, 10**12, 2**52):
        one = Stat()
        one.add(x)
        assert one.percentile(0.5) == x  # clamped to [min, max]


def test_every_bucket_holds_the_values_around_its_middle():
    xs = np.unique(np.r_[np.arange(0, 5000), (2.0 ** np.linspace(7, 52, 4000)).astype(np.int64)])
    idx = bucket_of(xs)
    assert np.all(np.diff(idx) >= 0) and idx.max() < NBUCKETS
    mids = np.array([bucket_middle(int(i)) for i in idx])
    assert np.all(np.abs(mids - xs) <= xs / 256 + 0.5)


def test_summary_only_statistics_keep_count_sum_and_max():
    st = Stat(histogram=False)
    st.add_many(np.array([5, 10, 15], np.int64))
    assert st.summary() == {"count": 3, "mean": 0.01, "min": 0.005, "max": 0.015}
    with pytest.raises(ValueError, match="detailed"):
        st.percentile(0.5)


def fill(buf: ScanStamps, rows: int, durations, start=1000, late=2e-6, period=0.001):
    """Write ``rows`` scans whose components take ``durations`` ns each (record included)."""
    for i in range(rows):
        t = start + i * 10_000
        buf.stamps[i * buf.width] = t
        for k, d in enumerate(durations):
            t += d
            buf.stamps[i * buf.width + 1 + k] = t
        buf.late[i] = late
        buf.wake[i] = i * period + late
        buf.sampled[i] = 1


def test_fold_gives_each_phase_and_component_its_time():
    tm = RunTiming(["dev", "shared"], ["dev"], ["b1", "b2"], ["dev"], detailed=True)
    buf = ScanStamps(1, 2, 1)
    assert buf.width == 6
    fill(buf, 100, [100, 200, 300, 400, 50])  # read dev, b1, b2, write dev, record
    tm.fold(buf, 100)
    fill(buf, 50, [100, 200, 300, 400, 50])
    tm.fold(buf, 50)
    s = tm.summary()
    assert s["phases"]["read"]["count"] == 150 and s["phases"]["read"]["p50"] == 0.1
    assert s["phases"]["blocks"]["mean"] == 0.5 and s["phases"]["write"]["max"] == 0.4
    assert s["phases"]["record"]["p99"] == 0.05 and s["execution"]["p50"] == 1.05
    assert s["blocks"] == {"b1": tm.block["b1"].summary(), "b2": tm.block["b2"].summary()}
    assert s["blocks"]["b2"]["p50"] == 0.3
    assert s["devices"]["dev"]["write"]["mean"] == 0.4 and s["devices"]["shared"]["read"] == {"count": 0}
    assert s["lateness"]["p50"] == 2.0
    assert s["period"]["count"] == 149 and s["period"]["p99"] == pytest.approx(1000.0, rel=1e-3)


def test_components_are_timed_on_the_sampled_rows_and_the_phases_on_every_row():
    tm = RunTiming(["d"], ["d"], ["b1", "b2"], [], detailed=True)
    buf = ScanStamps(1, 2, 0)  # columns: start, after d, after b1 (a component's only), after b2, after the record
    fill(buf, 64, [10, 20, 30, 5])
    for i in range(64):  # 1 in 4 sampled; the others' component column holds junk the fold must skip
        buf.sampled[i] = 1 if i % 4 == 0 else 0
        if i % 4:
            buf.stamps[i * buf.width + 2] = -10**9
    tm.fold(buf, 64)
    s = tm.summary()
    assert s["phases"]["read"]["count"] == 64 and s["execution"]["count"] == 64
    assert s["phases"]["blocks"]["p50"] == 0.05 and s["execution"]["p50"] == 0.065
    assert s["blocks"]["b1"]["count"] == 16 and s["blocks"]["b1"]["p50"] == 0.02
    assert s["blocks"]["b2"]["max"] == 0.03 and s["devices"]["d"]["read"]["count"] == 16


def test_components_keep_no_histogram_unless_detailed():
    tm = RunTiming(["d"], ["d"], ["b"], [])
    buf = ScanStamps(1, 1, 0)
    fill(buf, CHUNK, [10, 20, 5])
    tm.fold(buf, CHUNK)
    s = tm.summary()
    assert "p99" not in s["blocks"]["b"] and s["blocks"]["b"]["max"] == 0.02
    assert "p99" in s["phases"]["blocks"] and s["detailed"] is False
