"""sitl.battery: a pack discharged by rotor power, PX4's estimator (lib/battery/battery.cpp)."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from flightcore.errors import ConfigError
from flightcore.params import load_vehicle
from sitl import battery as b

PACK = b.load_battery()
VEH = load_vehicle()
HOVER = (VEH.hover_omega_rad_s,) * 4


def test_shaft_power_is_reaction_torque_times_speed():
    w = 400.0
    assert b.rotor_shaft_power_w((w, w, 0.0, 0.0), VEH) == pytest.approx(
        2 * VEH.drag_coeff_nm_s2 * w ** 3)
    p_el = b.electrical_power_w(HOVER, VEH, PACK)
    assert p_el == pytest.approx(b.rotor_shaft_power_w(HOVER, VEH) / 0.5 + 5.0)
    assert 50.0 < p_el < 80.0                       # ~60 W hover (battery.toml)


def test_current_solves_power_through_the_internal_resistance():
    i = b.pack_current_a(12.0, 0.06, 60.0)
    assert (12.0 - 0.06 * i) * i == pytest.approx(60.0)
    assert b.pack_current_a(12.0, 0.06, 1e6) == pytest.approx(12.0 / (2 * 0.06))   # collapse
    assert b.pack_current_a(12.0, 0.06, 0.0) == 0.0


def test_voltage_sags_under_load_and_falls_with_charge():
    s = b.initial_state(PACK)
    assert s.voltage_v == pytest.approx(3 * 4.2)
    loaded = b.step(s, 200.0, 0.01, PACK)
    assert loaded.voltage_v == pytest.approx(PACK.ocv_v(loaded.soc) - loaded.current_a * 0.06)
    assert loaded.voltage_v < s.voltage_v - 0.5
    assert PACK.ocv_v(0.2) < PACK.ocv_v(0.8)


def test_hover_flight_time_and_coulomb_counting():
    s = b.initial_state(PACK)
    p = b.electrical_power_w(HOVER, VEH, PACK)
    t = 0
    while s.soc > 0.0 and t < 3600:
        s = b.step(s, p, 1.0, PACK)
        t += 1
    assert 15 * 60 < t < 30 * 60                    # the Hummingbird's ~20 min
    assert s.discharged_mah == pytest.approx(PACK.capacity_mah, rel=0.01)
    assert s.remaining == 0.0


def test_estimate_follows_px4_fusion_and_time_remaining():
    """Battery::estimateStateOfCharge (capacity known: never above the coulomb count) and
    Battery::computeRemainingTime (remaining capacity / average current)."""
    s = b.initial_state(PACK)
    p = b.electrical_power_w(HOVER, VEH, PACK)
    for _ in range(600):
        s = b.step(s, p, 1.0, PACK)
    assert s.remaining <= 1.0 - s.discharged_mah / PACK.capacity_mah + 1e-12
    assert s.remaining == pytest.approx(s.soc, abs=0.02)
    rep = b.report(s, PACK)
    want = s.remaining * PACK.capacity_mah / (s.avg_current_a * 1000.0) * 3600.0
    assert rep.time_remaining_s == round(want)
    assert rep.battery_remaining_pct == round(100 * s.remaining)
    assert rep.voltages_mv[:3] == (round(1000 * s.voltage_v / 3),) * 3
    assert rep.voltages_mv[3:] == (65535,) * 7
    assert rep.current_ca == round(100 * s.current_a)


def test_disarmed_average_current_does_not_move():
    s = b.initial_state(PACK)
    s = b.step(s, 5.0, 1.0, PACK, armed=False)
    assert s.avg_current_a == 0.0 and b.report(s, PACK).time_remaining_s == 0


def test_tiny_pack_keeps_state_of_charge():
    s = b.step(b.initial_state(PACK), 60.0, 60.0, PACK)
    s2, p2 = b.with_capacity(s, PACK, 10.0)
    assert p2.capacity_mah == 10.0 and s2.soc == s.soc and s2.remaining == s.soc
    with pytest.raises(ConfigError):
        b.with_capacity(s, PACK, 0.0)


def test_bad_input_is_ignored_and_bad_files_rejected(tmp_path):
    s = b.initial_state(PACK)
    assert b.step(s, math.nan, 0.01, PACK) == s
    assert b.step(s, 10.0, -1.0, PACK) == s
    with pytest.raises(ConfigError):
        replace(PACK, ocv_soc=(0.0, 0.5, 0.4, 1.0), ocv_cell_v=(3.0, 3.5, 3.6, 4.2))
    bad = tmp_path / "pack.toml"
    bad.write_text("[battery]\nname = 'x'\n")
    with pytest.raises(ConfigError, match="missing"):
        b.load_battery(bad)
