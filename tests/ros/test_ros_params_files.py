"""The parameters files in ros/params load with ``--ros-args --params-file`` into each node's config."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from m4bt.config import M4Config
from m4bt.ros.drive_node import CONFIG_SECTIONS as DRIVE_SECTIONS
from m4bt.ros.flight_node import CONFIG_SECTIONS as FLIGHT_SECTIONS
from m4bt.ros.parameters import declare_config_parameters
from m4bt.ros.perception_node import CONFIG_SECTIONS as PERCEPTION_SECTIONS
from m4bt.ros.runtime import RosRuntime

PARAMS = Path(__file__).resolve().parents[2] / "ros" / "params"
SECTIONS = {
    "m4bt_drive": DRIVE_SECTIONS,
    "m4bt_flight": FLIGHT_SECTIONS,
    "m4bt_perception": PERCEPTION_SECTIONS,
    "m4bt_executive": tuple(vars(M4Config()).keys()),
}


def _flattened(values: dict, prefix: str = "") -> dict[str, object]:
    flat: dict[str, object] = {}
    for name, value in values.items():
        if isinstance(value, dict):
            flat |= _flattened(value, f"{prefix}{name}.")
        else:
            flat[f"{prefix}{name}"] = value
    return flat


@pytest.mark.parametrize("node_name", sorted(SECTIONS))
def test_each_nodes_parameters_file_loads_into_its_config(node_name: str) -> None:
    path = PARAMS / f"{node_name}.yaml"
    expected = _flattened(yaml.safe_load(path.read_text())[node_name]["ros__parameters"])
    assert expected, path
    arguments = ["--ros-args", "--params-file", str(path)]
    with RosRuntime(node_name, arguments=arguments) as ros:
        config = declare_config_parameters(ros.node, M4Config(), SECTIONS[node_name])
    for dotted, value in expected.items():
        section, *rest = dotted.split(".")
        loaded = getattr(config, section)
        for name in rest:
            loaded = getattr(loaded, name)
        assert (list(loaded) if isinstance(loaded, tuple) else loaded) == value, dotted
