"""The ring of rows between the scan thread and a writer process (hilsplc.record.ring): rows arrive whole
and in order across the ring's wrap, the drainer frees the ring while the writer's main thread is stalled
(a disk that blocks the writes), and a full backlog fills the ring, which the scan thread then reports."""
from __future__ import annotations

import pytest

from hilsplc.errors import RecordError
from hilsplc.record import ring as ringmod
from hilsplc.record.ring import HEAD, TAIL, WRITTEN, Drainer, Ring, RingReader
from hilsplc.testing import wait_until


@pytest.fixture
def small(monkeypatch):
    monkeypatch.setattr(ringmod, "capacity_for", lambda width: 16)


def take_all(reader: RingReader) -> list[tuple[float, ...]]:
    out: list[tuple[float, ...]] = []
    while True:
        n, rows = reader.rows(5)
        if not n:
            return out
        out += list(rows)
        reader.done(n)


def test_rows_arrive_whole_and_in_order_across_the_wrap(small):
    values = [0.0, 0.0]
    ring = Ring(3)
    reader = RingReader(ring.spec())
    row = ring.bind_row(values, lambda: "full")
    got = []
    for k in range(100):  # six laps of a 16-row ring, drained now and then
        values[0], values[1] = float(k), -float(k)
        row(k * 0.5)
        if k % 7 == 6:
            reader.drain()
            got += take_all(reader)
    reader.drain()
    got += take_all(reader)
    assert got == [(k * 0.5, float(k), -float(k)) for k in range(100)]
    assert ring.header[HEAD] == ring.header[TAIL] == ring.header[WRITTEN] == 100
    ring.close()


def test_the_drainer_frees_the_ring_while_the_writer_is_stalled(small):
    """The writer's main thread writes nothing (a stalled disk) while the run commits 50 times the ring:
    the drainer thread holds them in the backlog, and the scan thread never finds the ring full."""
    values = [0.0]
    ring = Ring(2)
    reader = RingReader(ring.spec())
    Drainer([reader])
    row = ring.bind_row(values, lambda: "full")
    for k in range(800):
        values[0] = float(k)
        wait_until(lambda: ring.header[HEAD] - ring.header[TAIL] < 16, 10, interval=0.0005)  # the drainer's pace
        row(float(k))
    wait_until(lambda: ring.header[TAIL] == 800, 10)
    assert ring.header[WRITTEN] == 0 and reader.pending() == 800  # all of them in the backlog, none written
    assert take_all(reader) == [(float(k), float(k)) for k in range(800)]
    assert reader.pending() == 0
    ring.close()


def test_a_full_backlog_leaves_the_ring_full_and_the_scan_thread_says_why(small):
    ring = Ring(2)
    reader = RingReader(ring.spec(), backlog_bytes=16 * 8 * 2)  # room for one ring's rows
    row = ring.bind_row([1.0], lambda: ring.behind("CSV"))
    for k in range(16):
        row(float(k))
    assert reader.drain() == 16 and reader.drain() == 0
    for k in range(16):
        row(float(16 + k))
    assert reader.drain() == 0  # the backlog is full: the ring stays full
    with pytest.raises(RecordError, match=r"fell behind by 16 rows: its ring and its backlog \(up to 256 MiB\)"):
        row(32.0)
    assert [r[0] for r in take_all(reader)] == [float(k) for k in range(16)]
    assert reader.drain() == 16  # room again
    assert [r[0] for r in take_all(reader)] == [float(k) for k in range(16, 32)]
    ring.close()


def test_a_failed_ring_is_not_drained(small):
    ring = Ring(2)
    reader = RingReader(ring.spec())
    ring.bind_row([1.0], lambda: "full")(0.0)
    reader.fail("scan.csv: No space left on device", 28)
    assert reader.drain() == 0 and ring.failure() == "scan.csv: No space left on device"
    ring.close()
