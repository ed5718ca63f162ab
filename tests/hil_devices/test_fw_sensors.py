"""Encoder quantisation and status; pressure transducer resolution, range and noise
statistics (seeded)."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_model.encoder import EncoderConfig, EncoderNode, JointEncoder
from firmware_model.pressure import PressureConfig, PressureNode, PressureTransducer
from firmware_model.signals import GaussianNoise, node_rng

TWO_PI = 2 * math.pi


# ----------------------------------------------------------------------------- encoder

@settings(max_examples=300, deadline=None)
@given(st.floats(-25.0, 25.0, allow_nan=False))
def test_encoder_nearest_count_within_half_lsb(angle):
    enc = JointEncoder(EncoderConfig())
    c, status = enc.sample(angle, 0.0)
    lsb = TWO_PI / 2**20
    assert abs(c * lsb - angle) <= 0.5 * lsb * (1 + 1e-9)
    assert status == "OK"


@settings(max_examples=300, deadline=None)
@given(st.floats(-25.0, 25.0, allow_nan=False), st.sampled_from([2**12, 2**16, 2**20, 10000]))
def test_encoder_floor_count_is_the_code_below(angle, cpr):
    enc = JointEncoder(EncoderConfig(counts_per_rev=cpr, rounding="floor"))
    c, _ = enc.sample(angle, 0.0)
    lsb = TWO_PI / cpr
    err = angle - c * lsb
    assert -1e-9 * lsb <= err < lsb * (1 + 1e-9)


def test_encoder_quantisation_error_is_uniform():
    """Over many angles the error of the nearest count is uniform on +-LSB/2:
    mean 0, standard deviation LSB/sqrt(12)."""
    enc = JointEncoder(EncoderConfig(counts_per_rev=2**12))
    lsb = TWO_PI / 2**12
    angles = np.random.default_rng(3).uniform(-3, 3, 20000)
    err = np.array([enc.quantise(a) * lsb - a for a in angles])
    assert abs(err.mean()) < 0.02 * lsb
    assert err.std() == pytest.approx(lsb / math.sqrt(12), rel=0.03)
    assert np.abs(err).max() <= 0.5 * lsb * (1 + 1e-9)


def test_encoder_node_reports_dbc_position_exactly(e2e, node_ids):
    from hdfra_rt.can.codec import Codec

    ctl = Codec("hdfra-e2e", node="Controller")
    node = EncoderNode("EncoderJ1", e2e, node_ids["EncoderJ1"], 0)
    node.boot(0.0)
    for k, angle in enumerate([0.0, 1e-7, -0.7853981, 2.5, -12.3456789]):
        status, pos = node.sample(angle, k * 0.01)
        d = ctl.decode(*node.frame((status, pos)))
        assert d.status == 0
        assert d.values["Position"] == pos                       # bit for bit
        assert abs(pos - angle) <= 0.5 * TWO_PI / 2**20 + 1e-15


def test_encoder_with_coarser_resolution_is_rescaled_to_the_bus_grid(e2e, node_ids):
    node = EncoderNode("EncoderJ2", e2e, node_ids["EncoderJ2"], 1, EncoderConfig(counts_per_rev=2**14))
    node.boot(0.0)
    _, pos = node.sample(0.123456, 0.0)
    lsb = TWO_PI / 2**14
    assert pos == pytest.approx(round(0.123456 / lsb) * lsb, abs=1e-15)


def test_encoder_alarm_out_of_range_with_emcy_and_reset():
    enc = JointEncoder(EncoderConfig(range_rev=1.0))
    c, s = enc.sample(7.0, 0.0)
    assert s == "ALARM" and c == 2**20
    assert [e.code for e in enc.emcy_out] == ["POSITION_OUT_OF_RANGE"]
    enc.sample(7.0, 0.01)
    assert len(enc.emcy_out) == 1                               # once per episode
    _, s = enc.sample(6.0, 1.0)
    assert s == "OK" and enc.emcy_out[-1].code == "ERROR_RESET"


def test_encoder_speed_warning_and_injected_alarm():
    enc = JointEncoder(EncoderConfig(max_speed_rad_s=1.0))
    enc.sample(0.0, 0.0)
    assert enc.sample(0.005, 0.01)[1] == "OK"                   # 0.5 rad/s
    assert enc.sample(0.025, 0.02)[1] == "WARNING"              # 2 rad/s
    enc.set_alarm(True)
    assert enc.sample(0.025, 0.03)[1] == "ALARM"
    assert enc.emcy_out[-1].code == "SENSOR"


# ----------------------------------------------------------------------------- pressure

def test_pressure_resolution_and_range_without_noise():
    dev = PressureTransducer(PressureConfig(noise_sigma_pa=0.0))
    a, b, s = dev.sample(12_345_678.0, 250.0, 0.0)
    assert (a, b, s) == (12_345_500.0, 0.0, "OK")
    a, b, s = dev.sample(33e6, -1e5, 0.001)
    assert (a, b, s) == (32e6, 0.0, "OVER_RANGE")
    assert [e.code for e in dev.emcy_out] == ["SENSOR_OUT_OF_RANGE"]
    dev.sample(1e6, 1e6, 0.002)
    assert dev.status == "OK" and dev.emcy_out[-1].code == "ERROR_RESET"


def test_pressure_noise_statistics():
    """Readings of a constant pressure: mean within 3 standard errors of the truth,
    standard deviation sqrt(sigma^2 + res^2/12) (noise plus quantisation) within 3 %,
    no correlation between successive samples or between the two ports."""
    cfg = PressureConfig()
    dev = PressureTransducer(cfg, GaussianNoise(node_rng(7, 0x30)))
    p_true = 14_150_123.0
    n = 20000
    r = np.array([dev.sample(p_true, p_true, k * 2e-3)[:2] for k in range(n)])
    expected_sd = math.sqrt(cfg.noise_sigma_pa**2 + cfg.resolution_pa**2 / 12)
    for port in (0, 1):
        x = r[:, port]
        assert abs(x.mean() - p_true) < 3 * expected_sd / math.sqrt(n)
        assert x.std() == pytest.approx(expected_sd, rel=0.03)
        assert np.all(np.mod(x, cfg.resolution_pa) == 0)
        lag1 = np.corrcoef(x[:-1], x[1:])[0, 1]
        assert abs(lag1) < 4 / math.sqrt(n)
    assert abs(np.corrcoef(r[:, 0], r[:, 1])[0, 1]) < 4 / math.sqrt(n)


def test_pressure_noise_is_seeded_per_node():
    def run(seed, node):
        dev = PressureTransducer(PressureConfig(), GaussianNoise(node_rng(seed, node)))
        return [dev.sample(1e7, 1e7, 0.0)[0] for _ in range(2000)]

    assert run(1, 0x30) == run(1, 0x30)
    assert run(1, 0x30) != run(2, 0x30)
    assert run(1, 0x30) != run(1, 0x31)


def test_pressure_node_frame_carries_the_reported_values(e2e, node_ids):
    from hdfra_rt.can.codec import Codec

    ctl = Codec("hdfra-e2e", node="Controller")
    node = PressureNode("PressureJ3", e2e, node_ids["PressureJ3"], 2, PressureConfig(),
                        GaussianNoise(node_rng(0, node_ids["PressureJ3"])))
    node.boot(0.0)
    for k in range(50):
        vals = node.sample(2e6 + 1e5 * k, 30e6 - 1e5 * k, k * 2e-3)
        d = ctl.decode(*node.frame(vals))
        assert d.status == 0
        assert (d.values["Status"], d.values["PressureA"], d.values["PressureB"]) == vals
