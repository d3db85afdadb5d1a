"""BehaviorTree.CPP v4 XML trees: import (hardened), export, round trips and the Groot2 palette."""

from __future__ import annotations

import textwrap
import xml.etree.ElementTree as ElementTree
from pathlib import Path
from typing import Any

import pytest

from m4bt.executive.mission import validate_mission
from m4bt.tree import DEFAULT_REGISTRY, LoadedTree, TreeError, load_tree, placeholder_leaf, validate_file
from m4bt.tree.commands import convert_main, schema_main, show_main, validate_main
from m4bt.tree.xml_export import tree_to_xml, tree_to_yaml
from m4bt.tree.xml_source import MAX_XML_DEPTH
from tests.tree.tree_testing import REGISTRY, write

ROOT = Path(__file__).parents[2]
DEFAULT_TREE = ROOT / "trees" / "default.yaml"


def shape(tree: LoadedTree) -> list[tuple[str, str, str, dict[str, Any], dict[str, str]]]:
    """What makes two trees equal: each node's path, kind, behaviour, parameters and keys, in order."""
    return [(path, i.kind, i.type_name, i.params, i.ports) for path, i in tree.nodes.items()]


def load(path: Path, **kwargs: Any) -> LoadedTree:
    return load_tree(path, leaf_override=placeholder_leaf, **kwargs)


def test_the_default_tree_round_trips_through_xml_and_yaml(tmp_path: Path) -> None:
    original = load(DEFAULT_TREE, supplied_keys=["/goals"])
    as_xml = write(tmp_path, "default.xml", tree_to_xml(original))
    from_xml = load(as_xml, supplied_keys=["/goals"])
    assert shape(from_xml) == shape(original)
    assert from_xml.inputs == original.inputs
    back = write(tmp_path, "back.yaml", tree_to_yaml(from_xml))
    assert shape(load(back)) == shape(original)
    assert validate_file(as_xml) == [], "the XML checks on its own: its inputs come from <TreeNodesModel>"


def test_m4bt_convert_both_ways(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    xml_file, yaml_file = tmp_path / "d.xml", tmp_path / "d.yaml"
    assert convert_main([str(DEFAULT_TREE), "--to", "xml", "-o", str(xml_file)]) == 0
    assert convert_main([str(xml_file), "--to", "yaml", "-o", str(yaml_file)]) == 0
    assert shape(load(yaml_file)) == shape(load(DEFAULT_TREE))
    assert convert_main([str(tmp_path / "missing.xml"), "--to", "yaml"]) == 2
    assert "tree file not found" in capsys.readouterr().err


BTCPP_TREE = """
<root BTCPP_format="4" main_tree_to_execute="Mission">
  <include path="lib/flight.xml"/>
  <BehaviorTree ID="Mission">
    <Sequence name="Mission">
      <ReadOdometry/>
      <NextGoal/>
      <ReactiveFallback name="Go">
        <GoalReached/>
        <ReactiveSequence name="Ground">
          <RetryUntilSuccessful num_attempts="3">
            <ComputePathToPose name="Plan"/>
          </RetryUntilSuccessful>
          <FollowPath/>
          <ForceFailure><GoalReached name="Check"/></ForceFailure>
        </ReactiveSequence>
        <SubTree ID="Fly" target="{goal}"/>
        <SubTree ID="Fly" name="FlyShared" _autoremap="true"/>
        <SubTree ID="Stop"/>
      </ReactiveFallback>
    </Sequence>
  </BehaviorTree>
  <TreeNodesModel>
    <SubTree ID="Mission">
      <input_port name="goals">the goals</input_port>
      <input_port name="target">where FlyShared flies</input_port>
    </SubTree>
  </TreeNodesModel>
</root>
"""
FLIGHT = """
<root BTCPP_format="4">
  <BehaviorTree ID="Fly">
    <Timeout msec="1500">
      <Sequence><TransformTo mode="aerial"/><Action ID="FlyTo" target="{target}"/></Sequence>
    </Timeout>
  </BehaviorTree>
  <BehaviorTree ID="Stop"><StopRobot/></BehaviorTree>
</root>
"""


def test_a_btcpp_tree_with_nav2_names_subtrees_and_includes(tmp_path: Path) -> None:
    write(tmp_path, "lib/flight.xml", FLIGHT)
    path = write(tmp_path, "mission.xml", BTCPP_TREE)
    tree = load(path)
    nodes = tree.nodes
    assert nodes["/Mission/Go/Ground/Retry"].kind == "retry"
    assert nodes["/Mission/Go/Ground/Retry"].params == {"attempts": 3}
    assert nodes["/Mission/Go/Ground/Retry/Plan"].type_name == "ComputeGroundPath", "Nav2 name mapped"
    assert nodes["/Mission/Go"].params == {"memory": False}
    assert nodes["/Mission"].params == {"memory": True}
    assert nodes["/Mission/Go/Ground/SuccessIsFailure"].kind == "success_is_failure"
    assert nodes["/Mission/Go/Fly"].params == {"seconds": 1.5}
    assert nodes["/Mission/Go/Fly/Sequence/FlyTo"].ports == {"target": "/goal"}, "remapped"
    assert nodes["/Mission/Go/FlyShared/Sequence/FlyTo"].ports == {"target": "/target"}, "autoremap"
    assert nodes["/Mission/Go/Fly/Sequence/TransformTo"].params == {"mode": "aerial"}
    assert nodes["/Mission/Go/Stop"].type_name == "StopRobot"
    assert tree.inputs == {"/goals": "the goals", "/target": "where FlyShared flies"}


def test_a_subtree_port_of_the_same_name(tmp_path: Path) -> None:
    write(tmp_path, "lib/flight.xml", FLIGHT)
    path = write(
        tmp_path,
        "t.xml",
        '<root BTCPP_format="4"><include path="lib/flight.xml"/>'
        '<BehaviorTree ID="M"><SubTree ID="Fly" name="F" target="{=}"/></BehaviorTree>'
        '<TreeNodesModel><SubTree ID="M"><input_port name="target"/></SubTree></TreeNodesModel></root>',
    )
    assert load(path).nodes["/M/Sequence/FlyTo"].ports == {"target": "/target"}


def errors_of(text: str, tmp_path: Path, name: str = "t.xml") -> list[TreeError]:
    return validate_file(write(tmp_path, name, text), registry=REGISTRY)


def only_error(text: str, tmp_path: Path) -> TreeError:
    errors = errors_of(text, tmp_path)
    assert len(errors) == 1, "\n".join(map(str, errors))
    return errors[0]


def test_xml_that_is_not_well_formed(tmp_path: Path) -> None:
    error = only_error(
        '<root BTCPP_format="4">\n  <BehaviorTree ID="A">\n    <Scripted>\n  </BehaviorTree>\n</root>\n',
        tmp_path,
    )
    assert (error.line, error.column) == (4, 5)
    assert error.message == "XML is not well formed: mismatched tag"
    assert error.file.endswith("t.xml")


@pytest.mark.parametrize(
    ("text", "line", "message"),
    [
        (
            '<root BTCPP_format="4">\n  <BehaviorTree>\n    <Scripted/>\n  </BehaviorTree>\n</root>',
            2,
            "a <BehaviorTree> needs an ID",
        ),
        (
            '<root BTCPP_format="4" main_tree_to_execute="Mian">\n'
            '  <BehaviorTree ID="Main"><Scripted/></BehaviorTree>\n</root>',
            1,
            "main_tree_to_execute 'Mian' names no BehaviorTree",
        ),
        (
            '<root BTCPP_format="4">\n<BehaviorTree ID="A"><Scripted/></BehaviorTree>\n'
            '<BehaviorTree ID="B"><Scripted/></BehaviorTree>\n</root>',
            1,
            "2 BehaviorTree IDs and no main_tree_to_execute",
        ),
        (
            '<root BTCPP_format="3">\n<BehaviorTree ID="A"><Scripted/></BehaviorTree></root>',
            1,
            "BTCPP_format '3' is not supported",
        ),
        ("<tree/>", 1, "the top element is <tree>"),
        (
            '<root>\n<BehaviorTree ID="A">\n  <Scripted _skipWhen="x"/>\n</BehaviorTree></root>',
            3,
            "attribute '_skipWhen' of <Scripted> is not supported",
        ),
        (
            '<root>\n<BehaviorTree ID="A">\n  <SubTree ID="A" x="3"/>\n</BehaviorTree></root>',
            3,
            "SubTree port 'x' has the literal value '3'",
        ),
        (
            '<root>\n<BehaviorTree ID="A">\n'
            "  <Inverter><Scripted/><Scripted/></Inverter>\n</BehaviorTree></root>",
            3,
            "<Inverter> decorates exactly one child, found 2",
        ),
    ],
)
def test_bad_xml_trees(tmp_path: Path, text: str, line: int, message: str) -> None:
    error = only_error(text, tmp_path)
    assert error.line == line
    assert error.message == message


def test_an_unsupported_node_is_named(tmp_path: Path) -> None:
    error = only_error(
        '<root>\n<BehaviorTree ID="A">\n  <Sequence>\n    <Scripted/>\n    <Scriptd/>\n'
        "  </Sequence>\n</BehaviorTree></root>",
        tmp_path,
    )
    assert (error.line, error.column) == (5, 5)
    assert error.message == "unknown behaviour 'Scriptd'" and error.suggestions == ("Scripted",)


BILLION_LAUGHS = """<?xml version="1.0"?>
<!DOCTYPE lolz [
 <!ENTITY lol "lol">
 <!ENTITY lol2 "&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;">
 <!ENTITY lol3 "&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;">
]>
<root BTCPP_format="4"><BehaviorTree ID="A"><Scripted name="&lol3;"/></BehaviorTree></root>
"""


def test_entity_expansion_is_refused(tmp_path: Path) -> None:
    error = only_error(BILLION_LAUGHS, tmp_path)
    assert error.message == "XML entity declaration 'lol' refused"
    assert error.line == 3


def test_external_entities_are_refused(tmp_path: Path) -> None:
    secret = write(tmp_path, "secret.txt", "SECRET")
    text = (
        f'<?xml version="1.0"?>\n<!DOCTYPE root [ <!ENTITY xxe SYSTEM "file://{secret}"> ]>\n'
        '<root BTCPP_format="4"><BehaviorTree ID="A"><Scripted name="&xxe;"/></BehaviorTree></root>\n'
    )
    error = only_error(text, tmp_path)
    assert error.message == "XML external entity 'xxe' refused"
    assert "SECRET" not in str(error)


def test_nesting_is_capped(tmp_path: Path) -> None:
    depth = MAX_XML_DEPTH + 5
    text = '<root><BehaviorTree ID="A">' + "<Inverter>" * depth + "<Scripted/>" + "</Inverter>" * depth
    error = only_error(text + "</BehaviorTree></root>", tmp_path)
    assert error.message == f"XML nesting deeper than {MAX_XML_DEPTH} elements"


def test_subtree_recursion_is_an_error(tmp_path: Path) -> None:
    text = (
        '<root main_tree_to_execute="A">\n<BehaviorTree ID="A"><SubTree ID="B"/></BehaviorTree>\n'
        '<BehaviorTree ID="B"><SubTree ID="A"/></BehaviorTree>\n</root>'
    )
    errors = errors_of(text, tmp_path)
    assert errors and all("subtree cycle" in error.message for error in errors)


def test_validate_show_and_missions_take_xml(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    write(tmp_path, "lib/flight.xml", FLIGHT)
    tree = write(tmp_path, "mission.xml", BTCPP_TREE)
    assert validate_main([str(tree)]) == 0
    assert show_main([str(tree), "--format", "ascii"]) == 0
    assert "Plan  [ComputeGroundPath]" in capsys.readouterr().out
    mission = write(tmp_path, "m.yaml", "tree: mission.xml\nbackend: ros\ngoals: [[1, 2]]\n")
    assert validate_mission(mission) == []


def test_schema_format_groot_lists_every_behaviour(tmp_path: Path) -> None:
    out = tmp_path / "model.xml"
    assert schema_main(["--format", "groot", "-o", str(out)]) == 0
    model = ElementTree.fromstring(out.read_text()).find("TreeNodesModel")
    assert model is not None
    by_id = {element.get("ID"): element for element in model}
    assert {spec.name for spec in DEFAULT_REGISTRY} <= set(by_id)
    assert by_id["GoalReached"].tag == "Condition" and by_id["FollowPath"].tag == "Action"
    mode = by_id["TransformTo"].find("input_port[@name='mode']")
    assert mode is not None and mode.get("type") == "std::string" and "aerial" in (mode.text or "")
    path = by_id["FollowPath"].find("input_port[@name='path']")
    assert (
        path is not None
        and path.get("default") == "{" + DEFAULT_REGISTRY.get("FollowPath").reads["path"].key + "}"
    )
    assert by_id["rate_limiter"].tag == "Decorator"
    port_types = {
        (leaf, port.get("name")): port.get("type")
        for leaf in ("ComputeGroundPath", "FollowPath", "TransformTo")
        for port in by_id[leaf]
    }
    assert port_types[("ComputeGroundPath", "goal")] == "tuple"
    assert port_types[("ComputeGroundPath", "odometry")] == "Odometry"
    assert port_types[("ComputeGroundPath", "plan")] == "StampedPlan"
    assert port_types[("FollowPath", "path")] == "ndarray"
    assert port_types[("FollowPath", "command")] == "VelocityCommand"
    assert port_types[("TransformTo", "robot_mode")] == "Mode"
    untyped = [
        f"{spec.name}.{name}"
        for spec in DEFAULT_REGISTRY
        for name, port in {**spec.reads, **spec.writes}.items()
        if port.type is None
    ]
    assert untyped == [], "every port of a shipped behaviour declares its type"


EVERY_KIND = """
inputs: {mode: the mode, ready: a flag}
subtrees:
  Inner:
    root:
      sequence: Inner
      memory: true
      children:
        - {script: Count, code: "n := 1; n += 1"}
        - {script_condition: Positive, code: "n > 0"}
root:
  sequence: All
  memory: true
  children:
    - {set_blackboard: Zero, key: "{n}", value: 0}
    - {set_blackboard: Copy, key: "{m}", value: "{n}"}
    - {wait: Pause, seconds: 0.25}
    - delay: Later
      seconds: 0.5
      child: {behaviour: StopRobot, _skipIf: "!ready", _onSuccess: "stopped := true"}
    - precondition: IfReady
      if: ready
      else: SUCCESS
      child:
        keep_running_until_failure: Loop
        child: {behaviour: StopRobot, name: Again}
    - switch: ByMode
      value: "@mode"
      cases: [GROUND, AERIAL]
      children:
        - {behaviour: StopRobot, name: A}
        - {behaviour: StopRobot, name: B}
        - {behaviour: StopRobot, name: C}
    - switch: Computed
      value: "n + 1"
      cases: [1]
      children: [{behaviour: StopRobot, name: One}, {behaviour: StopRobot, name: Other}]
    - if_then_else: If
      children: [{script_condition: C1, code: "ready"}, {behaviour: StopRobot, name: T}]
    - while_do_else: While
      children:
        - {script_condition: C2, code: "ready"}
        - {behaviour: StopRobot, name: T}
        - {behaviour: StopRobot, name: E}
    - try_catch: Try
      children: [{behaviour: StopRobot, name: T}, {behaviour: StopRobot, name: Catch}]
    - pipeline_sequence: Pipe
      children: [{behaviour: StopRobot, name: P1}, {behaviour: StopRobot, name: P2}]
    - recovery: Recover
      retries: 2
      children: [{behaviour: StopRobot, name: Main}, {behaviour: StopRobot, name: Fix}]
    - round_robin: RR
      children: [{behaviour: StopRobot, name: R1}, {behaviour: StopRobot, name: R2}]
    - rate_limiter: Nav2Rate
      hz: 2.0
      between: running
      child: {behaviour: StopRobot}
    - subtree: Inner
      name: InnerOne
"""


def full_shape(tree: LoadedTree) -> list[tuple[Any, ...]]:
    return [(*entry, tree.nodes[entry[0]].conditions) for entry in shape(tree)]


def test_every_kind_and_condition_round_trips(tmp_path: Path) -> None:
    original = load(write(tmp_path, "every.yaml", EVERY_KIND))
    text = tree_to_xml(original)
    for name in (
        "<Script ",
        "<ScriptCondition ",
        "<SetBlackboard ",
        "<Sleep ",
        "<Delay ",
        "<Precondition ",
        "<KeepRunningUntilFailure ",
        "<Switch2 ",
        "<switch ",
        "<IfThenElse ",
        "<WhileDoElse ",
        "<TryCatch ",
        "<PipelineSequence ",
        "<RecoveryNode ",
        "<RoundRobin ",
        "<RateController ",
        '_skipIf="!@ready"',
    ):
        assert name in text, name
    from_xml = load(write(tmp_path, "every.xml", text))
    assert full_shape(from_xml) == full_shape(original)
    back = load(write(tmp_path, "back.yaml", tree_to_yaml(from_xml)))
    assert full_shape(back) == full_shape(original)


def test_btcpp_names_of_scripts_waits_and_switches(tmp_path: Path) -> None:
    path = write(
        tmp_path,
        "t.xml",
        """
        <root BTCPP_format="4">
          <BehaviorTree ID="M">
            <Sequence>
              <Script code="count := 0; mode := 'ground'"/>
              <SetBlackboard output_key="answer" value="42"/>
              <Sleep msec="200"/>
              <Wait wait_duration="1.5"/>
              <Switch2 variable="{mode}" case_1="ground" case_2="aerial">
                <StopRobot name="Drive"/><StopRobot name="Fly"/><StopRobot name="Other"/>
              </Switch2>
              <RecoveryNode number_of_retries="4">
                <StopRobot name="Go"/><StopRobot name="Clear"/>
              </RecoveryNode>
              <ScriptCondition code="count == 0 &amp;&amp; answer == 42" _onFailure="count += 1"/>
            </Sequence>
          </BehaviorTree>
        </root>
        """,
    )
    nodes = load(path).nodes
    assert nodes["/M/SetBlackboard"].params == {"key": "/answer", "value": 42}
    assert nodes["/M/Wait"].params == {"seconds": 0.2} and nodes["/M/Wait_2"].params == {"seconds": 1.5}
    assert nodes["/M/Switch"].params == {"value": "@mode", "cases": ["ground", "aerial"]}
    assert nodes["/M/Recovery"].params == {"retries": 4}
    assert nodes["/M/ScriptCondition"].conditions == {"_onFailure": "@count += 1"}
    [error] = errors_of('<root><BehaviorTree ID="A"><Script code="x := "/></BehaviorTree></root>', tmp_path)
    assert "expected a value, found the end of the script" in error.message and error.line == 1


def test_a_large_xml_file_is_refused(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from m4bt.tree import xml_source

    monkeypatch.setattr(xml_source, "MAX_XML_BYTES", 64)
    text = '<root><BehaviorTree ID="A"><Scripted name="' + "x" * 100 + '"/></BehaviorTree></root>'
    error = only_error(text, tmp_path)
    assert error.message == "XML tree file larger than 64 bytes"


def test_uids_for_groot2_are_written_and_ignored_on_import(tmp_path: Path) -> None:
    original = load(DEFAULT_TREE)
    uids = {path: number for number, path in enumerate(original.nodes, start=1)}
    text = tree_to_xml(original, uids=uids)
    root = ElementTree.fromstring(text).find("BehaviorTree/*")
    assert root is not None and root.get("_uid") == "1"
    assert text.count("_uid=") == len(original.nodes)
    assert shape(load(write(tmp_path, "uids.xml", text))) == shape(original)


def test_m4bt_run_runs_an_xml_tree(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from m4bt.run import cli_main
    from tests.behaviours.fakes import with_factory

    with_factory(monkeypatch, "sim", "tests.behaviours.fakes:create_backend")
    write(
        tmp_path,
        "tree.xml",
        '<root BTCPP_format="4"><BehaviorTree ID="Mission">'
        '<Sequence name="Mission"><NextGoal/><StopRobot/></Sequence></BehaviorTree>'
        '<TreeNodesModel><SubTree ID="Mission"><input_port name="goals"/></SubTree></TreeNodesModel></root>',
    )
    mission = write(tmp_path, "m.yaml", "tree: tree.xml\ngoals: [[1, 2]]\n")
    assert cli_main([str(mission), "--out", str(tmp_path / "out"), "--quiet"]) == 0
    assert (tmp_path / "out" / "events.jsonl").is_file()


NAV2_RECOVERY = """
<root BTCPP_format="4" main_tree_to_execute="Navigate">
  <BehaviorTree ID="Navigate">
    <Sequence>
      <ReadOdometry/>
      <NextGoal/>
      <ComputePathToPose goal="{goal}" path="{path}" planner_id="GridBased" error_code_id="{code}"/>
      <FollowPath path="{path}" controller_id="FollowPath" goal_checker_id="general_goal_checker"/>
      <ClearEntireCostmap name="ClearGlobal" service_name="global_costmap/clear_entirely_global_costmap"/>
      <ClearCostmapAroundRobot service_name="local_costmap/clear_around_local_costmap" reset_distance="2.0"/>
      <Spin spin_dist="1.57" time_allowance="5" is_recovery="true" disable_collision_checks="false"/>
      <BackUp backup_dist="-0.2" backup_speed="0.05" server_name="backup_server" server_timeout="10"/>
      <BackUp name="Ours" distance_m="0.1"/>
      <Wait wait_duration="1.0"/>
    </Sequence>
  </BehaviorTree>
  <TreeNodesModel><SubTree ID="Navigate"><input_port name="goals"/></SubTree></TreeNodesModel>
</root>
"""


def test_nav2_recovery_leaves_import_with_their_attributes_as_m4bt_parameters(tmp_path: Path) -> None:
    """Nav2's leaves become m4bt's behaviours; the attributes that set what they do become
    parameters (in m4bt's units: a radius for the side of Nav2's cleared square, a positive
    reverse distance), those that name ROS servers, plugins and error outputs are dropped."""
    path = write(tmp_path, "nav2.xml", NAV2_RECOVERY)
    assert validate_file(path) == []
    nodes = load(path).nodes
    plan = nodes["/Navigate/ComputeGroundPath"]
    assert (plan.ports["goal"], plan.ports["path"]) == ("/goal", "/path")
    assert nodes["/Navigate/FollowPath"].ports["path"] == "/path"
    assert nodes["/Navigate/ClearGlobal"].type_name == "ClearEntireCostmap"
    assert nodes["/Navigate/ClearCostmapAroundRobot"].params == {"radius_m": 1.0}
    assert nodes["/Navigate/Spin"].params == {"angle_rad": 1.57, "time_allowance_s": 5.0}
    backup = nodes["/Navigate/BackUp"].params
    assert (backup["distance_m"], backup["speed_mps"]) == (0.2, 0.05)
    assert nodes["/Navigate/Ours"].params["distance_m"] == 0.1, "m4bt's own parameter names still work"
    assert nodes["/Navigate/Wait"].params == {"seconds": 1.0}


def test_a_nav2_leaf_without_collision_checks_or_with_a_bad_number_is_refused(tmp_path: Path) -> None:
    unchecked = NAV2_RECOVERY.replace('disable_collision_checks="false"', 'disable_collision_checks="true"')
    [error] = validate_file(write(tmp_path, "unchecked.xml", unchecked))
    assert (error.line, error.message) == (
        line_of(unchecked, "<Spin "),
        "<Spin> disable_collision_checks='true': m4bt never moves the robot without its footprint check",
    )
    wordy = NAV2_RECOVERY.replace('backup_dist="-0.2"', 'backup_dist="far"')
    [error] = validate_file(write(tmp_path, "wordy.xml", wordy))
    assert (error.line, error.message) == (
        line_of(wordy, "<BackUp backup_dist"),
        "<BackUp> backup_dist='far' is not a number",
    )


def line_of(text: str, start: str) -> int:
    """The 1-based line of the file written from ``text`` (as ``write`` writes it) that holds ``start``."""
    lines = textwrap.dedent(text).lstrip("\n").splitlines()
    return next(number for number, line in enumerate(lines, 1) if start in line)
