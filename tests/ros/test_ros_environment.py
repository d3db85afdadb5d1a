"""The DDS environment: local-only discovery, the shared-memory profile, domains, cleanup, CLI."""

from __future__ import annotations

import fcntl
import json
import os
import subprocess
import sys
import tempfile
import xml.etree.ElementTree as ElementTree
from pathlib import Path

import pytest

from m4bt.cli import main as m4bt_main
from m4bt.ros.environment import (
    SESSION_DOMAIN_IDS,
    dds_environment,
    fastdds_profile_path,
    fastdds_shm_entries,
    remove_abandoned_fastdds_files,
    session_domain_id,
)

FASTDDS_XML = "{http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles}"


def test_local_environment_keeps_dds_on_this_machine(tmp_path: Path) -> None:
    base = {"ROS_LOCALHOST_ONLY": "1", "ROS_STATIC_PEERS": "192.168.1.7", "PATH": "/bin"}
    environment = dds_environment(domain_id=42, ros_home=tmp_path, base=base)
    child = environment.for_child(base)
    assert child["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert child["ROS_STATIC_PEERS"] == ""
    assert "ROS_LOCALHOST_ONLY" not in child
    assert child["ROS_DOMAIN_ID"] == "42" and environment.domain_id == 42
    assert child["ROS_HOME"] == str(tmp_path) and environment.ros_home == tmp_path
    assert child["RMW_IMPLEMENTATION"] == "rmw_fastrtps_cpp"
    assert child["FASTRTPS_DEFAULT_PROFILES_FILE"] == str(fastdds_profile_path("local"))
    assert child["SKIP_DEFAULT_XML_FILE"] == "1"
    assert child["PATH"] == "/bin"
    assert base["ROS_LOCALHOST_ONLY"] == "1"  # the base itself is untouched


def test_local_profile_is_shared_memory_only_with_a_4_mib_segment() -> None:
    root = ElementTree.parse(fastdds_profile_path("local")).getroot()
    descriptors = root.findall(f".//{FASTDDS_XML}transport_descriptor")
    assert [d.findtext(f"{FASTDDS_XML}type") for d in descriptors] == ["SHM"]
    assert descriptors[0].findtext(f"{FASTDDS_XML}segment_size") == str(4 * 1024 * 1024)
    participant = root.find(f".//{FASTDDS_XML}participant")
    assert participant is not None and participant.get("is_default_profile") == "true"
    assert participant.findtext(f".//{FASTDDS_XML}useBuiltinTransports") == "false"


def test_network_environment_discovers_the_subnet_and_keeps_static_peers(tmp_path: Path) -> None:
    base = {
        "ROS_DOMAIN_ID": "17",
        "ROS_STATIC_PEERS": "robot.local",
        "RMW_IMPLEMENTATION": "rmw_cyclonedds_cpp",
    }
    child = dds_environment("network", ros_home=tmp_path, base=base).for_child(base)
    assert child["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SUBNET"
    assert child["ROS_DOMAIN_ID"] == "17"  # taken from the base environment
    assert child["ROS_STATIC_PEERS"] == "robot.local"
    assert child["RMW_IMPLEMENTATION"] == "rmw_cyclonedds_cpp"  # an explicit choice is kept
    types = [
        d.findtext(f"{FASTDDS_XML}type")
        for d in ElementTree.parse(child["FASTRTPS_DEFAULT_PROFILES_FILE"])
        .getroot()
        .iter(f"{FASTDDS_XML}transport_descriptor")
    ]
    assert types == ["SHM", "UDPv4"]


def test_each_call_without_ros_home_gets_a_fresh_one() -> None:
    first, second = dds_environment(domain_id=3).ros_home, dds_environment(domain_id=3).ros_home
    try:
        assert first != second and first.is_dir() and second.is_dir()
    finally:
        first.rmdir()
        second.rmdir()


@pytest.mark.parametrize(
    ("domain_id", "base", "message"),
    [
        (233, {}, "outside 0..232"),
        (-1, {}, "outside 0..232"),
        (None, {"ROS_DOMAIN_ID": "x"}, "not an integer"),
    ],
)
def test_bad_domain_ids_are_refused(domain_id: int | None, base: dict[str, str], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        dds_environment(domain_id=domain_id, ros_home="/tmp", base=base)


def test_unknown_scope_is_refused() -> None:
    with pytest.raises(ValueError, match="unknown DDS scope 'lan'"):
        dds_environment("lan", domain_id=1, ros_home="/tmp")  # type: ignore[arg-type]


def test_session_domain_ids_stay_in_1_to_101() -> None:
    ids = {session_domain_id(pid) for pid in range(5000, 5300)}
    assert ids == set(SESSION_DOMAIN_IDS) and min(ids) == 1 and max(ids) == 101
    assert session_domain_id(1234) != session_domain_id(1235)


def test_this_session_runs_in_its_own_domain_on_localhost() -> None:
    assert os.environ["ROS_DOMAIN_ID"] == str(session_domain_id())
    assert os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"


def test_abandoned_fastdds_files_are_removed_and_held_ones_kept(tmp_path: Path) -> None:
    for name in [
        "fastrtps_0123456789abcdef",
        "fastrtps_0123456789abcdef_el",
        "fastrtps_port7411",
        "fastrtps_port7411_el",
        "sem.fastrtps_port7411_mutex",
        "fastrtps_fedcba9876543210",
        "fastrtps_fedcba9876543210_el",
        "other_program_segment",
    ]:
        (tmp_path / name).touch()
    held = os.open(tmp_path / "fastrtps_port7411_el", os.O_RDONLY)  # a live participant's port
    fcntl.flock(held, fcntl.LOCK_SH)
    try:
        assert "other_program_segment" not in fastdds_shm_entries(tmp_path)
        removed = remove_abandoned_fastdds_files(
            fastdds_shm_entries(tmp_path) - {"fastrtps_fedcba9876543210", "fastrtps_fedcba9876543210_el"},
            tmp_path,
        )
    finally:
        os.close(held)
    assert sorted(removed) == ["fastrtps_0123456789abcdef", "fastrtps_0123456789abcdef_el"]
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "fastrtps_fedcba9876543210",  # not named by the caller: not its own
        "fastrtps_fedcba9876543210_el",
        "fastrtps_port7411",
        "fastrtps_port7411_el",
        "other_program_segment",
        "sem.fastrtps_port7411_mutex",
    ]


def test_ros_env_command_prints_shell_lines(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    assert m4bt_main(["ros", "env", "--domain-id", "9", "--ros-home", str(tmp_path)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert "unset ROS_LOCALHOST_ONLY" in lines
    assert "export ROS_DOMAIN_ID=9" in lines
    assert "export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST" in lines
    assert f"export FASTRTPS_DEFAULT_PROFILES_FILE={fastdds_profile_path('local')}" in lines


def test_ros_env_command_prints_json_and_refuses_a_bad_domain(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    assert (
        m4bt_main(
            ["ros", "env", "--json", "--scope", "network", "--domain-id", "5", "--ros-home", str(tmp_path)]
        )
        == 0
    )
    document = json.loads(capsys.readouterr().out)
    assert document["set"]["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SUBNET" and document["unset"] == [
        "ROS_LOCALHOST_ONLY"
    ]
    assert m4bt_main(["ros", "env", "--domain-id", "500", "--ros-home", str(tmp_path)]) == 2
    assert "outside 0..232" in capsys.readouterr().err


def test_importing_m4bt_ros_without_rclpy_says_how_to_install_it() -> None:
    code = "import sys; sys.modules['rclpy'] = None; import m4bt.ros"
    result = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        timeout=30,
        cwd=Path(__file__).parents[2],
    )
    assert result.returncode != 0
    assert (
        "ImportError: m4bt.ros needs ROS 2 Jazzy's Python packages, and rclpy cannot be found"
        in result.stderr
    )
    assert "pip install 'm4bt[ros]'" in result.stderr


def test_ros_env_command_honours_ros_home_and_creates_no_folder(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("TMPDIR", str(tmp_path))  # a temporary folder made by the command would land here
    monkeypatch.setattr(tempfile, "tempdir", None)
    monkeypatch.setenv("ROS_HOME", str(tmp_path / "my-ros-home"))
    assert m4bt_main(["ros", "env", "--domain-id", "9"]) == 0
    assert f"export ROS_HOME={tmp_path / 'my-ros-home'}" in capsys.readouterr().out.splitlines()
    monkeypatch.delenv("ROS_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert m4bt_main(["ros", "env", "--domain-id", "9"]) == 0
    assert f"export ROS_HOME={tmp_path / 'home' / '.ros'}" in capsys.readouterr().out.splitlines()
    assert list(tmp_path.iterdir()) == []  # nothing created: neither a temporary folder nor ~/.ros
