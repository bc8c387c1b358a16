"""The deployment's [sensors]: a profile that carries the inertial sensors (inertial, fd)
on a real bus must name the installed case IMU's and platform gyro's presets, whose noise
the indirect prediction's rate filter and the cross-check weigh (docs/vehicle.md)."""

from __future__ import annotations

import pytest

from controller.deploy.config import config_from_dict, load_raw
from controller.errors import ConfigError
from controller.laws import case_estimate
from controller.laws.gyro_figures import GYRO_FIGURES
from controller.node.stabilization import case_rate_filter


def _vehicle(profile: str | None, sensors: dict | None = None) -> dict:
    _, data = load_raw("vehicle-can0")
    if profile is not None:
        data["bus"]["wire_profile"] = profile
    if sensors is not None:
        data["sensors"] = sensors
    return data


def test_inertial_profile_on_a_real_bus_without_sensors_is_one_clear_error():
    profile = "inertial"
    with pytest.raises(ConfigError) as err:
        config_from_dict(_vehicle(profile))
    msg = str(err.value)
    assert "\n" not in msg
    assert msg.startswith("sensors.case_imu: ")
    assert f'"{profile}"' in msg and "socketcan" in msg and "adis16495" in msg


@pytest.mark.parametrize(("table", "missing"), [
    ({"platform_gyro": "tactical_fog"}, "case_imu"),
    ({"case_imu": "adis16495"}, "platform_gyro"),  # the gates would take an ideal gyro
])
def test_a_sensors_table_without_either_preset_is_the_same_error(table, missing):
    with pytest.raises(ConfigError, match=rf"^sensors\.{missing}: .*needs \[sensors\] {missing}"):
        config_from_dict(_vehicle("inertial", table))


def test_stated_case_imu_is_taken_and_weighs_the_filter():
    cfg = config_from_dict(_vehicle("inertial", {"case_imu": "adis16495",
                                                 "platform_gyro": "tactical_fog"}))
    assert cfg.sensors.case_imu == "adis16495"
    assert cfg.sensors.platform_gyro == "tactical_fog"
    # the node's filter from it: the ADIS16495's noise, not the wire's LSB alone
    profile = cfg.loop.wire_profile
    adis = case_rate_filter(cfg.sensors.case_imu, 0.002, profile, 156.25)
    ideal = case_rate_filter(None, 0.002, profile, 156.25)
    arw = GYRO_FIGURES["adis16495"].arw_rad_rt_s
    assert adis.noise_rad_s == pytest.approx(
        case_estimate.measurement_noise_rad_s(0.002, arw, 2e-7), rel=0.05)
    assert adis.noise_rad_s > 10.0 * ideal.noise_rad_s  # 5.9e-4 against 4.1e-5 rad/s


def test_unknown_preset_is_refused():
    with pytest.raises(ConfigError, match="case_imu"):
        config_from_dict(_vehicle("inertial", {"case_imu": "adis"}))


def test_relative_profile_and_the_virtual_bus_need_no_sensors():
    assert config_from_dict(_vehicle(None)).sensors is None  # the shipped vehicle-can0
    _, data = load_raw("emulator")
    data["bus"]["wire_profile"] = "inertial"
    assert config_from_dict(data).sensors is None


@pytest.mark.parametrize("key", ["case_imu_seed", "platform_gyro_seed"])
def test_the_emulators_noise_seeds_are_no_deployment_keys(key):
    """A deployment's [sensors] names the installed units; the seeds of the bench
    scenario's [sensors] draw the emulator's noise and mean nothing on a vehicle: one
    unknown-key error naming the key, not a value taken silently."""
    table = {"case_imu": "adis16495", "platform_gyro": "tactical_fog", key: 3}
    with pytest.raises(ConfigError, match=rf"^unknown key sensors\.{key} "):
        config_from_dict(_vehicle("inertial", table))
