"""Net F/T RDT: records against the documented layout, the HTTP XML configuration
and units, and the NetFTDriver against SimNetFT (bias, streaming, faults)."""

from __future__ import annotations

import dataclasses
import socket
import struct
import time

import numpy as np
import pytest

from wtp.drivers import open_sensor_driver
from wtp.drivers.netft import (
    CMD_SET_BIAS,
    CMD_START_REALTIME,
    STATUS_ERROR,
    NetFTConfig,
    NetFTDriver,
    decode_record,
    encode_request,
    read_netft_config,
)
from wtp.errors import DriverError, ProtocolError
from wtp.profiles import load_sensor
from wtp.sim.netfaults import NetFaultSettings
from wtp.sim.netft_server import SimNetFT

LBF_IN_N = 4.4482216152605          # 1 lbf = 0.45359237 kg × 9.80665 m/s² (exact)
LBF_IN_IN_NM = LBF_IN_N * 0.0254    # 1 lbf·in


class FakeWrench:
    """Counts that say which sample they are (Tz = sample number)."""

    def __init__(self, base=(1_000_000, -2_000_000, 3_000_000, 4000, -5000, 0), status=0):
        self.base = np.array(base, dtype=np.int64)
        self.n = 0
        self.status = status

    def sample(self):
        self.n += 1
        counts = self.base.copy()
        counts[5] = self.n
        return counts.astype(np.int32), self.status


def _sim(source=None, **kw):
    return SimNetFT(source or FakeWrench(), "127.0.0.1", 0, 0, **kw)


def _driver(sim, **kw):
    return NetFTDriver("127.0.0.1", sim.address[1], sim.http_address[1], **kw)


def _read(driver, timeout=0.05):
    return driver.receive(time.monotonic() + timeout)


def test_record_layout_is_big_endian_as_documented():
    raw = struct.pack(">III6i", 7, 9, 0, 1, -2, 3, -4, 5, -6)
    sample = decode_record(raw, si_per_count=np.full(6, 0.5))
    assert (sample.rdt_seq, sample.ft_seq, sample.status) == (7, 9, 0)
    assert list(sample.counts) == [1, -2, 3, -4, 5, -6]
    assert list(sample.wrench) == [0.5, -1, 1.5, -2, 2.5, -3]
    assert encode_request(CMD_START_REALTIME, 0) == b"\x12\x34\x00\x02\x00\x00\x00\x00"
    assert encode_request(CMD_SET_BIAS, 0) == b"\x12\x34\x00\x42\x00\x00\x00\x00"
    for bad in (raw[:-1], raw + b"\0", b"", raw * 2):
        with pytest.raises(ProtocolError):
            decode_record(bad)


def test_configuration_is_read_from_the_xml_pages():
    with _sim(counts_per_force=1_000_000, counts_per_torque=1_000_000, serial="FT31337",
              prodname="Net F/T <sim> & co") as sim:
        config = read_netft_config("127.0.0.1", sim.http_address[1])
        assert sim.counters.http_requests == 2
    assert config == NetFTConfig(1e6, 1e6, "N", "N-m", "Net F/T <sim> & co", "FT31337")
    assert config.si_per_count.tolist() == [1e-6] * 6


def test_imperial_units_are_converted_to_si():
    source = FakeWrench(base=(1000, -500, 250, 2000, 0, 0))
    with _sim(source, counts_per_force=1000, counts_per_torque=2000, force_unit="lbf",
              torque_unit="lbf-in") as sim, _driver(sim) as driver:
        driver.start()
        sim.step_once()
        sample = _read(driver)
    assert list(sample.wrench[:3]) == pytest.approx([LBF_IN_N, -0.5 * LBF_IN_N, 0.25 * LBF_IN_N])
    assert sample.wrench[3] == pytest.approx(LBF_IN_IN_NM)
    assert sample.wrench[5] == pytest.approx(LBF_IN_IN_NM / 2000)


def test_unknown_unit_is_refused_clearly():
    with _sim(force_unit="furlong") as sim:
        with pytest.raises(DriverError, match="force unit 'furlong'"):
            _driver(sim)


def test_missing_xml_field_is_refused():
    class NoCpt(SimNetFT):
        def api_xml(self):
            return b"<netft><cfgcpf>1000000</cfgcpf><scfgfu>N</scfgfu></netft>"

    with NoCpt(FakeWrench(), "127.0.0.1", 0, 0) as sim:
        with pytest.raises(DriverError, match="cfgcpt"):
            _driver(sim)


def test_no_http_answer_gives_a_hint():
    with socket.socket() as probe:          # a port where nothing listens
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    with pytest.raises(DriverError, match="is the sensor on"):
        NetFTDriver("127.0.0.1", 49152, port, timeout=0.5)


def test_start_stop_count_and_bias():
    with _sim() as sim, _driver(sim) as driver:
        assert sim.step_once() is False             # not streaming yet
        driver.start()
        samples = []
        for _ in range(5):
            sim.step_once()
            samples.append(_read(driver))
        assert [s.rdt_seq for s in samples] == [1, 2, 3, 4, 5]
        assert [s.counts[5] for s in samples] == [1, 2, 3, 4, 5]
        assert list(samples[0].wrench[:3]) == pytest.approx([1.0, -2.0, 3.0])
        assert all(s.ok for s in samples)
        driver.bias()                               # subtracts sample 5 from now on
        sim.step_once()
        biased = _read(driver)
        assert list(biased.counts) == [0, 0, 0, 0, 0, 1]
        driver.stop()
        assert sim.step_once() is False and _read(driver, 0.01) is None
        driver.start(sample_count=3)                # exactly three records
        sent, got = [], []
        for _ in range(5):
            sent.append(sim.step_once())
            got.append(_read(driver, 0.01 if sent[-1] else 0.0))
        assert sent == [True, True, True, False, False]
        assert sim.counters.starts == 2 and sim.counters.stops == 1 and sim.counters.biases == 1
        # rdt_sequence continues across starts, ft_sequence keeps increasing
        assert [s.rdt_seq for s in got[:3]] == [7, 8, 9] and got[3:] == [None, None]
        ft = [s.ft_seq for s in samples + [biased] + got[:3]]
        assert ft == sorted(set(ft))
        assert driver.stats.received == 9 and driver.stats.dropped == 0


def test_a_new_start_takes_the_stream_over():
    with _sim() as sim, _driver(sim) as first, _driver(sim) as second:
        first.start()
        sim.step_once()
        assert _read(first) is not None
        second.start()
        sim.step_once()
        assert _read(second) is not None and _read(first, 0.01) is None
        assert sim.streaming_to == second.address


def test_error_status_is_passed_on_and_counted():
    with _sim(FakeWrench(status=STATUS_ERROR | 0x4)) as sim, _driver(sim) as driver:
        driver.start()
        sim.step_once()
        sample = _read(driver)
    assert not sample.ok and sample.status == STATUS_ERROR | 0x4
    assert driver.status_errors == 1


def test_bad_requests_are_counted_by_the_simulator():
    with _sim() as sim, socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as client:
        for junk in (b"", b"\x12\x34\x00\x02", struct.pack(">HHI", 0x4321, 2, 0),
                     struct.pack(">HHI", 0x1234, 0x77, 0)):
            client.sendto(junk, sim.address)
        time.sleep(0.01)
        sim.step_once()
        assert sim.counters.malformed == 4 and sim.streaming_to is None


@pytest.mark.parametrize("kind", ["loss", "burst", "reorder", "corrupt", "delay"])
def test_network_faults_are_counted_by_the_driver(kind):
    netfaults = {
        "loss": NetFaultSettings(loss=0.1, seed=1),
        "burst": NetFaultSettings(burst_length=25, burst_start_s=0.1),
        "reorder": NetFaultSettings(reorder=0.1, seed=2),
        "corrupt": NetFaultSettings(corrupt=0.1, seed=3),
        # 1 kHz, 4.5 ms during [0.1, 0.2) s: the record of 0.199 s is due at
        # 0.2035 s, those of 0.200..0.203 s queue behind it (FIFO), and all
        # arrive with the one of 0.204 s: 6 at once, 5 of them stale
        "delay": NetFaultSettings(delay_ms=4.5, delay_start_s=0.1, delay_duration_s=0.1),
    }[kind]
    got = []
    with _sim(netfaults=netfaults) as sim, _driver(sim) as driver:
        driver.start()
        sim.handle_requests()
        time.sleep(0.005)
        sim.handle_requests()
        for _ in range(400):
            sim.emit()
            sample = driver.receive(time.monotonic())
            if sample is not None:
                got.append(sample.rdt_seq)
    n, s = sim.netfault_counts, driver.stats
    trailing = sim.counters.records - got[-1]
    assert s.malformed == n.corrupted
    assert s.out_of_order == n.reordered
    assert s.dropped == n.lost + n.burst_lost + n.corrupted - trailing
    assert s.received == sim.counters.records - n.lost - n.burst_lost - n.corrupted - n.reordered
    if kind == "delay":
        assert n.delayed == 100 and s.late == 5
    else:
        assert n.lost + n.burst_lost + n.corrupted + n.reordered > 10


def test_records_from_a_wrong_source_are_ignored_and_counted():
    intruder = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        intruder.bind(("127.0.0.2", 0))
    except OSError as exc:  # pragma: no cover
        pytest.skip(f"cannot bind 127.0.0.2: {exc}")
    with _sim() as sim, _driver(sim) as driver, intruder:
        driver.start()
        intruder.sendto(struct.pack(">III6i", 50, 50, 0, 9, 9, 9, 9, 9, 9), driver.address)
        sim.step_once()
        sample = _read(driver)
    assert sample.rdt_seq == 1 and driver.stats.wrong_source == 1


def test_streaming_at_1khz_in_a_thread_loses_nothing():
    with _sim(rate_hz=1000.0) as sim, _driver(sim) as driver:
        sim.start()
        with pytest.raises(DriverError, match="thread"):
            sim.step_once()
        driver.start()
        end = time.monotonic() + 1.0
        seqs = []
        while time.monotonic() < end:
            sample = driver.receive(time.monotonic() + 0.02)
            if sample is not None:
                seqs.append(sample.rdt_seq)
        driver.stop()
        sim.stop()
        assert sim.error is None
    s = driver.stats
    assert s.received > 200
    assert s.dropped == 0 and s.out_of_order == 0 and s.malformed == 0
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)


def test_factory_reads_the_profile_link():
    with _sim() as sim:
        profile = load_sensor("ati-mini45")
        link = dataclasses.replace(profile.link, port=sim.address[1],
                                   http_port=sim.http_address[1])
        with open_sensor_driver(dataclasses.replace(profile, link=link)) as driver:
            assert isinstance(driver, NetFTDriver)
            assert driver.config.counts_per_force == profile.counts_per_force
        bad = dataclasses.replace(profile, link=dataclasses.replace(link, protocol="can"))
        with pytest.raises(DriverError, match="not supported"):
            open_sensor_driver(bad)


def test_the_newest_record_survives_the_datagrams_drained_after_it():
    """Older records are only checked, the newest is parsed: it must come
    back intact however many late, malformed or foreign datagrams follow."""
    from wtp.drivers.netft import NetFTDriver, encode_record

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as box, \
            socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as stranger:
        box.bind(("127.0.0.1", 0))
        stranger.bind(("127.0.0.1", 0))
        config = NetFTConfig(1e6, 1e6, "N", "N-m", "test", "T1")
        with NetFTDriver("127.0.0.1", box.getsockname()[1], config=config) as drv:
            to = drv.address
            for k in range(1, 6):
                box.sendto(bytes(encode_record(k, 10 * k, 0, [k, -k, 2 * k, 0, 0, k])), to)
            box.sendto(bytes(encode_record(3, 30, 0, [9] * 6)), to)     # out of order
            box.sendto(b"\x00" * 7, to)                                # malformed
            stranger.sendto(bytes(encode_record(99, 990, 0, [7] * 6)), to)
            time.sleep(0.05)
            s = drv.receive(time.monotonic() + 0.5)
            assert (s.rdt_seq, s.ft_seq, s.counts) == (5, 50, (5, -5, 10, 0, 0, 5))
            assert s.wrench[:3] == pytest.approx((5e-6, -5e-6, 10e-6))
            st = drv.stats
            assert (st.received, st.late, st.out_of_order, st.malformed, st.wrong_source) == \
                (5, 4, 1, 1, 1)
