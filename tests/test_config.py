"""Mission overrides of the typed configuration."""

import pytest

from m4bt.config import ConfigError, M4Config, apply_overrides


def test_defaults_carry_the_thesis_figures() -> None:
    config = M4Config()
    assert config.robot.track_width_m == 0.47
    assert config.drive.motor_ids == (9, 10, 11, 12)
    assert config.energy.drive_power_w / config.energy.drive_speed_mps == pytest.approx(150.0)
    assert config.energy.flight_power_w / config.energy.flight_speed_mps == pytest.approx(400.0)


def test_override_replaces_only_the_named_field() -> None:
    config = apply_overrides(
        M4Config(), {"energy": {"terrain_weight": 8}, "drive": {"motor_ids": [1, 2, 3, 4]}}
    )
    assert config.energy.terrain_weight == 8.0
    assert isinstance(config.energy.terrain_weight, float)
    assert config.drive.motor_ids == (1, 2, 3, 4)
    assert config.energy.drive_power_w == 45.0


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"energy": {"terain_weight": 8}}, "unknown parameter 'energy.terain_weight'"),
        ({"nope": {}}, "unknown parameter 'nope'"),
        ({"drive": {"baud_rate": "fast"}}, "'drive.baud_rate': expected int"),
        ({"drive": {"motor_ids": [1, 2]}}, "expected 4 values"),
        ({"energy": 3}, "energy: expected a mapping"),
        ({"planner": {"lethal_cost": True}}, "expected int"),
    ],
)
def test_bad_override_names_the_parameter(overrides: dict, message: str) -> None:
    with pytest.raises(ConfigError, match=message.replace("(", r"\(").replace(".", r"\.")):
        apply_overrides(M4Config(), overrides)
