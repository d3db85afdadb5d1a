"""Substitution rules files: swap leaves without Python, in tests and in ``m4bt run --substitute``."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from m4bt import testing
from m4bt.run import cli_main
from m4bt.testing import FAILURE, RUNNING, SUCCESS
from m4bt.tree import TreeLoadError
from m4bt.tree.substitution import load_substitution_rules
from m4bt.types import ReasonCode
from tests.behaviours.fakes import with_factory

ROOT = Path(__file__).parents[1]
SUBTREE = ROOT / "trees" / "transform_to_aerial.yaml"
RULES = """
test_nodes:
  Done: {steps: [SUCCESS]}
  SlowFlight:
    steps:
      - {status: RUNNING, times: 2}
      - SUCCESS
substitutions:
  StopRobot: Done
  "To*": Done
  FlyToTarget: SlowFlight
  ResetDetectors: {steps: [FAILURE], then: {status: FAILURE, reason: FLIGHT_FAILED}}
"""


def test_a_rules_file_drives_the_harness(tmp_path: Path) -> None:
    rules = tmp_path / "rules.yaml"
    rules.write_text(RULES, encoding="utf-8")
    tree = testing.load(SUBTREE, substitute=rules, inputs={"/target": (0, 0)})
    assert tree.tick_until(FAILURE, max_ticks=10) == 3
    tree.assert_order("FlyToTarget:RUNNING", "FlyToTarget:SUCCESS", "ResetDetectors:FAILURE")
    played = load_substitution_rules(rules)["ResetDetectors"]
    assert [played.at(i).status for i in range(2)] == [FAILURE, FAILURE]
    assert played.at(1).reason == ReasonCode.FLIGHT_FAILED


def test_json_rules(tmp_path: Path) -> None:
    rules = tmp_path / "rules.json"
    rules.write_text(
        json.dumps({"substitutions": {"*": {"steps": ["RUNNING", "SUCCESS"]}}}), encoding="utf-8"
    )
    script = load_substitution_rules(rules)["*"]
    assert [script.at(i).status for i in range(3)] == [RUNNING, SUCCESS, SUCCESS]


@pytest.mark.parametrize(
    ("text", "line", "message"),
    [
        ("substitutions:\n  A: Missing\n", 2, "unknown test node 'Missing'"),
        ("substitutions:\n  A: {steps: [DONE]}\n", 2, "not a status: 'DONE'"),
        (
            "substitutions:\n  A: {steps: [{status: SUCCESS, reason: NOPE}]}\n",
            2,
            "unknown reason code 'NOPE'",
        ),
        (
            "substitutions:\n  A: {steps: [{status: SUCCESS, times: 0}]}\n",
            2,
            "'times' must be an integer >= 1",
        ),
        ("substitutions:\n  A: {stepz: [SUCCESS]}\n", 2, "a test node needs 'steps'"),
        ("test_nodes: {}\n", 1, "a rules file needs 'substitutions'"),
        ("substitutions: {A: {steps: [SUCCESS]}}\nextra: 1\n", 2, "unknown key 'extra'"),
    ],
)
def test_bad_rules_files(tmp_path: Path, text: str, line: int, message: str) -> None:
    rules = tmp_path / "rules.yaml"
    rules.write_text(text, encoding="utf-8")
    with pytest.raises(TreeLoadError) as raised:
        load_substitution_rules(rules)
    assert any(error.line == line and message in error.message for error in raised.value.errors), raised.value


def test_m4bt_run_substitute(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    with_factory(monkeypatch, "sim", "tests.behaviours.fakes:create_backend")
    (tmp_path / "tree.yaml").write_text(
        "inputs: {goals: g}\nroot:\n  sequence: M\n  memory: true\n  children:\n"
        "    - behaviour: NextGoal\n    - behaviour: StopRobot\n",
        encoding="utf-8",
    )
    mission = tmp_path / "m.yaml"
    mission.write_text("tree: tree.yaml\ngoals: [[1, 2]]\n", encoding="utf-8")
    rules = tmp_path / "rules.yaml"
    rules.write_text("substitutions:\n  StopRobot: {steps: [{status: FAILURE, reason: SPIN}]}\n")
    assert (
        cli_main([str(mission), "--out", str(tmp_path / "out"), "--quiet", "--substitute", str(rules)]) == 1
    )
    assert "mission FAILED: SPIN" in capsys.readouterr().err
    rules.write_text("substitutions:\n  NoSuchLeaf: {steps: [SUCCESS]}\n")
    assert cli_main([str(mission), "--substitute", str(rules)]) == 2
    assert "substitution pattern 'NoSuchLeaf' matches no leaf" in capsys.readouterr().err
