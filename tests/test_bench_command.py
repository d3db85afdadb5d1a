"""``m4bt bench``: one suite imported and run, JSON out, clear errors for bad suites."""

import json
import subprocess
import sys

import pytest


def run_bench(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "m4bt", "bench", *args], capture_output=True, text=True, timeout=120
    )


def test_tree_suite_prints_one_json_object() -> None:
    result = run_bench("tree", "--json", "--ticks", "50", "--loads", "2")
    assert result.returncode == 0, result.stderr
    figures = json.loads(result.stdout)
    assert figures["tick_us"] > 0
    assert figures["load_ms"] > 0
    assert figures["load_xml_ms"] > 0 and figures["tick_conditions_us"] > 0 and figures["script_eval_us"] > 0


@pytest.mark.parametrize("args", [("nope",), ()])
def test_unknown_or_missing_suite_is_a_usage_error(args: tuple[str, ...]) -> None:
    result = run_bench(*args)
    assert result.returncode == 2
    assert "tree" in result.stderr and "Traceback" not in result.stderr


@pytest.mark.slow
def test_the_drive_suite_survives_every_wheel_fault_against_the_emulator() -> None:
    """The drive bench injects each fault a wheel can meet into the Protocol 2.0 emulator while a
    controller drives: the loop keeps cycling, the wheels stop, and the drive recovers. (A joint
    stall, which a wheel in velocity mode never sees, once counted as a fault not survived.)"""
    result = run_bench("drive", "--json", "--duration-s", "1")
    assert result.returncode == 0, result.stderr
    figures = json.loads(result.stdout)
    wheel_faults = {"no_reply", "corrupt_crc", "delayed_reply", "hardware_error", "disconnect"}
    assert set(figures["faults"]) == wheel_faults
    assert figures["faults_survived"] == figures["faults_injected"] == 5
    assert figures["faults_recovered"] == 5
