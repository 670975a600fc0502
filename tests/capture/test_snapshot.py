"""Snapshot buffer: means per period, holds, freshness counts, spike replacement."""

import numpy as np
import pytest

from wiimocapd.capture.snapshot import SnapshotBuffer


def test_mean_of_samples_since_last_snapshot():
    buf = SnapshotBuffer()
    buf.add(0, 0.001, (0.0, 0.0, 1.0))
    buf.add(0, 0.011, (0.2, 0.0, 1.0))
    f = buf.take(1 / 60)
    assert f.fresh[0] and f.n_samples[0] == 2
    np.testing.assert_allclose(f.accel_g[0], [0.1, 0.0, 1.0])
    assert f.ticks_since_fresh[0] == 0


def test_last_value_held_and_ticks_counted():
    buf = SnapshotBuffer()
    buf.add(3, 0.0, (1.0, 0.5, 0.0))
    buf.take(1 / 60)
    f2 = buf.take(2 / 60)
    f3 = buf.take(3 / 60)
    assert not f2.fresh[3] and not f3.fresh[3]
    np.testing.assert_allclose(f3.accel_g[3], [1.0, 0.5, 0.0])
    assert (f2.ticks_since_fresh[3], f3.ticks_since_fresh[3]) == (1, 2)


def test_never_seen_sensor_is_flagged_not_connected():
    buf = SnapshotBuffer()
    f = buf.take(1 / 60)
    assert not f.connected.any() and not f.fresh.any()
    assert (f.ticks_since_fresh > 1000).all()
    np.testing.assert_array_equal(f.accel_g, 0.0)


def test_out_of_range_value_replaced_by_last_good():
    buf = SnapshotBuffer()
    buf.add(1, 0.00, (0.0, 1.0, 0.0))
    buf.add(1, 0.01, (9.0, 1.0, 0.0))  # a Nunchuk cannot read 9 g
    f = buf.take(1 / 60)
    np.testing.assert_allclose(f.accel_g[1], [0.0, 1.0, 0.0])
    assert buf.spikes.out_of_range[1] == 1


def test_isolated_spike_replaced_from_neighbours():
    buf = SnapshotBuffer()
    buf.add(0, 0.00, (0.0, 0.0, 1.0))
    buf.add(0, 0.01, (3.5, -3.0, 1.0))  # in range but a lone jump of > 3 g
    buf.add(0, 0.02, (0.2, 0.0, 1.0))
    f = buf.take(1 / 60)
    assert buf.spikes.isolated[0] == 1
    # samples: 0.0, (0.0+0.2)/2 in place of the spike, 0.2
    np.testing.assert_allclose(f.accel_g[0], [0.1, 0.0, 1.0])


def test_real_step_is_kept():
    buf = SnapshotBuffer()
    buf.add(0, 0.00, (0.0, 0.0, 1.0))
    buf.add(0, 0.01, (3.4, 0.0, 1.0))
    buf.add(0, 0.02, (3.3, 0.0, 1.0))
    f = buf.take(1 / 60)
    assert buf.spikes.isolated[0] == 0
    np.testing.assert_allclose(f.accel_g[0], [(0 + 3.4 + 3.3) / 3, 0.0, 1.0])


def test_disconnect_flags_but_holds():
    buf = SnapshotBuffer()
    buf.add(2, 0.0, (0.0, 1.0, 0.0))
    buf.take(1 / 60)
    buf.set_connected(2, False)
    f = buf.take(2 / 60)
    assert not f.connected[2]
    np.testing.assert_allclose(f.accel_g[2], [0.0, 1.0, 0.0])


def test_bad_ranges_length():
    with pytest.raises(ValueError, match="expected 8 ranges"):
        SnapshotBuffer(ranges_g=(1.0,))


def test_nunchuk_garbage_within_range_caught_as_spike():
    # garbage Nunchuk bytes read up to ~2.5 g, inside its range: the tighter jump catches them
    buf = SnapshotBuffer()
    assert buf.kinds[:2] == ("remote", "nunchuk")
    buf.add(1, 0.00, (0.0, 1.0, 0.0))
    buf.add(1, 0.01, (-2.4, 1.0, 2.5))
    buf.add(1, 0.02, (0.1, 1.0, 0.0))
    f = buf.take(1 / 60)
    assert buf.spikes.isolated[1] == 1
    np.testing.assert_allclose(f.accel_g[1], [0.05, 1.0, 0.0])


def test_kinds_follow_names_not_positions():
    buf = SnapshotBuffer(("thigh_r", "shin_r"))
    assert buf.kinds == ("nunchuk", "remote")


def test_every_sample_is_filtered_as_the_spike_filter_says() -> None:
    """``add`` inlines the filter's normal case: on streams of normal samples, steps, lone
    spikes, garbage and NaN, the frames must be those of ``SpikeFilter.feed`` itself."""
    from wiimocapd.capture.snapshot import SpikeFilter, SpikeStats, _SensorState

    rng = np.random.default_rng(7)
    buf = SnapshotBuffer()
    n = buf.n_sensors
    ref = [_SensorState(range_g=st.range_g, jump_g=st.jump_g) for st in buf._states]
    stats = SpikeStats(np.zeros(n, np.int64), np.zeros(n, np.int64))
    sums = np.zeros((n, 3))
    counts = np.zeros(n, np.int64)
    held = np.zeros((n, 3))
    for tick in range(400):
        for _ in range(rng.integers(0, 14)):
            i = int(rng.integers(n))
            v = rng.normal(0.0, 0.3, 3) + np.array([0.0, 1.0, 0.0])
            kind = rng.random()
            if kind < 0.05:
                v = v + rng.choice([-1, 1]) * 4.0 * ref[i].jump_g * np.eye(3)[rng.integers(3)]
            elif kind < 0.08:
                v[rng.integers(3)] = np.nan
            elif kind < 0.12:
                v = v + 0.9 * ref[i].jump_g * rng.choice([-1, 1], 3)
            buf.add(i, tick / 60, v)
            for s in SpikeFilter.feed(ref[i], tuple(float(c) for c in v), stats, i):
                sums[i] += s
                counts[i] += 1
        frame = buf.take((tick + 1) / 60)
        got = counts > 0
        held[got] = sums[got] / counts[got, None]
        np.testing.assert_array_equal(frame.n_samples, counts)
        np.testing.assert_allclose(frame.accel_g, held, rtol=0, atol=1e-12)
        sums[:] = 0.0
        counts[:] = 0
    np.testing.assert_array_equal(buf.spikes.out_of_range, stats.out_of_range)
    np.testing.assert_array_equal(buf.spikes.isolated, stats.isolated)
    assert stats.isolated.sum() > 0 and stats.out_of_range.sum() > 0
