"""Scripts, pre- and post-conditions and the BT.CPP / Nav2 control nodes, built from YAML."""

from __future__ import annotations

from pathlib import Path

import py_trees
import pytest
from py_trees.common import Status

from m4bt.clock import ManualClock
from m4bt.executive.events import EventLog
from m4bt.executive.runner import TreeRunner
from m4bt.observe.btxml import TreeIndex
from m4bt.tree import LoadedTree, PortSpec, Registry, TreeError, load_tree, register_behaviour, validate_file
from m4bt.tree.controls import is_skipped
from m4bt.tree.script import ScriptError, ScriptRuntimeError, compile_script
from m4bt.types import Mode
from tests.tree.tree_testing import REGISTRY, RecordingLeaf, write

storage = py_trees.blackboard.Blackboard.storage


@pytest.fixture(autouse=True)
def clean_blackboard() -> None:
    py_trees.blackboard.Blackboard.clear()


def build(tmp_path: Path, text: str, clock: ManualClock | None = None, **kwargs: object) -> LoadedTree:
    return load_tree(
        write(tmp_path, "t.yaml", text), registry=REGISTRY, clock=clock or ManualClock(), **kwargs
    )  # type: ignore[arg-type]


def errors(tmp_path: Path, text: str) -> list[TreeError]:
    return validate_file(write(tmp_path, "t.yaml", text), registry=REGISTRY)


def tick(tree: LoadedTree, times: int = 1) -> list[Status]:
    statuses = []
    for _ in range(times):
        tree.root.tick_once()
        statuses.append(tree.root.status)
    return statuses


def leaf(tree: LoadedTree, path: str) -> RecordingLeaf:
    behaviour = tree.nodes[path].behaviour
    assert isinstance(behaviour, RecordingLeaf)
    return behaviour


# --------------------------------------------------------------------------- the language


def test_scripts_compute_compare_and_assign() -> None:
    code = compile_script("battery := battery - 0.1; low := battery < 0.2 && mode == AERIAL")
    values = {"/battery": 0.25, "/mode": Mode.AERIAL}
    assert code.evaluate(values) is True
    assert values["/battery"] == pytest.approx(0.15) and values["/low"] is True
    assert code.reads == ["/battery", "/mode"] and code.writes == ["/battery", "/low"]
    condition = compile_script(
        "(n > 2 || !ok) && reason != NO_PATH && name + '!' == 'a!'", allow_assignment=False
    )
    assert condition.truth({"/n": 1, "/ok": False, "/reason": "SPIN", "/name": "a"})
    assert compile_script("x > 1 ? 'big' : 'small'").evaluate({"/x": 3}) == "big"
    assert compile_script("@goal.x", resolve=lambda name: f"/ns/{name}").reads == ["/goal/x"]
    assert compile_script("k", resolve=lambda name: f"/ns/{name}").reads == ["/ns/k"]


@pytest.mark.parametrize(
    ("source", "message", "offset"),
    [
        ("x := ", "expected a value, found the end of the script", 5),
        ("x > 'a'", "'>' needs number, found a string", 4),
        ("1 + 'a'", "'+' of a string and a number", 2),
        ("a && 3", "'&&' needs boolean, found a number", 5),
        ("'open", "unclosed string", 0),
        ("x $ 1", "unexpected character '$'", 2),
        ("foo()", "unexpected '('", 3),
        ("x[0]", "unexpected character '['", 1),
        ("1 / 0", "division by zero", 2),
        ("", "empty script", 0),
        ("mode == 3 && mode == AERIAL || GROUND == 1", "'==' compares a Mode with a number", 38),
    ],
)
def test_script_errors_give_the_fault_and_its_place(source: str, message: str, offset: int) -> None:
    with pytest.raises(ScriptError) as raised:
        compile_script(source)
    assert raised.value.message.startswith(message)
    assert raised.value.offset == offset


def test_no_code_runs_from_a_script() -> None:
    for source in ("__import__('os')", "open('x')", "x.y()", "[1]", "{}", "lambda: 1"):
        with pytest.raises(ScriptError):
            compile_script(source)


def test_conditions_may_not_assign_and_inputs_are_read_only() -> None:
    with pytest.raises(ScriptError, match="a condition cannot assign"):
        compile_script("x = 1", allow_assignment=False)
    with pytest.raises(ScriptError, match="read-only input"):
        compile_script("goals := 1", read_only={"/goals"})


def test_runtime_faults_are_script_runtime_errors() -> None:
    with pytest.raises(ScriptRuntimeError, match="key '/x' is not set"):
        compile_script("x + 1").evaluate({})
    with pytest.raises(ScriptRuntimeError, match="needs numbers"):
        compile_script("x + 1").evaluate({"/x": "a"})
    with pytest.raises(ScriptRuntimeError, match="not true or false"):
        compile_script("x").truth({"/x": 3})


# --------------------------------------------------------------------------- in trees


def test_script_nodes_in_a_tree(tmp_path: Path) -> None:
    tree = build(
        tmp_path,
        """
        root:
          sequence: S
          memory: true
          children:
            - script: Init
              code: "count := 0; mode := GROUND"
            - script: Step
              code: "count += 1"
            - script_condition: Enough
              code: "count >= 1 && mode == GROUND"
            - set_blackboard: Copy
              key: "{copy}"
              value: "{count}"
            - set_blackboard: Label
              key: "{label}"
              value: done
        """,
    )
    assert tick(tree) == [Status.SUCCESS]
    assert storage["/count"] == 1 and storage["/copy"] == 1 and storage["/label"] == "done"
    assert {"/count", "/mode", "/copy", "/label"} <= tree.blackboard_keys
    assert tree.nodes["/S/Step"].params == {"code": "@count += 1"}, "recorded with absolute keys"
    assert tree.nodes["/S/Copy"].params == {"key": "/copy", "value": "{/count}"}


def test_a_script_error_names_file_line_and_column(tmp_path: Path) -> None:
    [error] = errors(tmp_path, 'root:\n  script_condition: C\n  code: "ready = true"\n')
    assert (error.line, error.column) == (3, 16), "the column of the = in the script"
    assert "a condition cannot assign ('=')" in error.message
    [unknown] = errors(tmp_path, 'root:\n  script_condition: C\n  code: "ready == true"\n')
    assert "blackboard key '/ready'" in unknown.message and unknown.line == 3, (
        "an unknown key is a load error"
    )
    [read_only] = errors(tmp_path, 'inputs: {goal: g}\nroot:\n  script: C\n  code: "goal := 1"\n')
    assert "read-only input" in read_only.message
    [not_boolean] = errors(tmp_path, 'root:\n  script_condition: C\n  code: "1 + 2"\n')
    assert "the condition gives a number, not true or false" in not_boolean.message


def test_a_script_error_in_a_value_of_several_lines_names_its_own_line_and_column(tmp_path: Path) -> None:
    literal = "root:\n  script: S\n  code: |\n    a := 1;\n    b := a == = 2\n"
    [error] = errors(tmp_path, literal)
    assert (error.line, error.column) == (5, 15), "the lone '=' after '==', in the block's second line"
    folded = "root:\n  script: S\n  code: >-\n    a := 1;\n      b := a == = 2\n"
    [error] = errors(tmp_path, folded)
    assert (error.line, error.column) == (5, 17), "a more indented line keeps its indentation"
    plain = "root:\n  script: S\n  code: a := 1;\n    b := a == = 2\n"
    [error] = errors(tmp_path, plain)
    assert (error.line, error.column) == (4, 15), "a plain value folded onto the next line"
    quoted = 'root:\n  script: S\n  code: "a := 1;\n    b := a == = 2"\n'
    [error] = errors(tmp_path, quoted)
    assert (error.line, error.column) == (4, 15), "a quoted value folded onto the next line"


def test_pre_and_post_conditions(tmp_path: Path) -> None:
    tree = build(
        tmp_path,
        """
        root:
          sequence: S
          memory: false
          children:
            - {script: Init, code: "armed := false; runs := 0; done := 0"}
            - behaviour: Scripted
              name: Fire
              _skipIf: "!armed"
              _onSuccess: "runs += 1"
              _post: "done += 1"
              params: {script: [SUCCESS]}
            - behaviour: Scripted
              name: Fail
              _failureIf: "runs > 0"
              params: {script: [SUCCESS]}
        """,
    )
    assert tick(tree) == [Status.SUCCESS]
    assert leaf(tree, "/S/Fire").ticks == 0, "skipped while not armed"
    assert storage["/runs"] == 0
    storage["/armed"] = True
    tree.nodes["/S/Init"].behaviour.code = compile_script("runs := 0")  # type: ignore[attr-defined]
    assert tick(tree) == [Status.FAILURE]
    assert leaf(tree, "/S/Fire").ticks == 1 and storage["/runs"] == 1 and storage["/done"] == 1
    assert leaf(tree, "/S/Fail").ticks == 1, "ticked on the first tick only: _failureIf held on the second"
    assert tree.nodes["/S/Fire"].conditions == {
        "_skipIf": "!@armed",
        "_onSuccess": "@runs += 1",
        "_post": "@done += 1",
    }


def test_while_halts_a_running_node_and_on_halted_runs(tmp_path: Path) -> None:
    tree = build(
        tmp_path,
        """
        inputs: {go: "keep going"}
        root:
          behaviour: Scripted
          name: Work
          _while: "go"
          _onHalted: "@halted := true"
          params: {script: [RUNNING]}
        """,
    )
    storage["/go"] = True
    assert tick(tree, 2) == [Status.RUNNING, Status.RUNNING]
    storage["/go"] = False
    assert tick(tree) == [Status.SUCCESS]
    work = leaf(tree, "/Work")
    assert work.halts == 1 and work.ticks == 2 and storage["/halted"] is True


def test_wait_and_delay_use_the_clock(tmp_path: Path) -> None:
    clock = ManualClock()
    tree = build(
        tmp_path,
        """
        root:
          sequence: S
          memory: true
          children:
            - wait: Pause
              seconds: 0.3
            - delay: Later
              seconds: 0.2
              child: {behaviour: Scripted, name: Go}
        """,
        clock,
    )
    statuses = []
    for _ in range(6):
        statuses += tick(tree)
        clock.advance(0.1)
    assert statuses == [Status.RUNNING] * 5 + [Status.SUCCESS]
    assert leaf(tree, "/S/Later/Go").ticks == 1


def test_if_then_else_and_while_do_else(tmp_path: Path) -> None:
    text = """
    root:
      {kind}: Choice
      children:
        - {{script_condition: Ok, code: "ok"}}
        - behaviour: Scripted
          name: Then
          params: {{script: [RUNNING]}}
        - behaviour: Scripted
          name: Else
          params: {{script: [RUNNING]}}
    inputs: {{ok: flag}}
    """
    storage["/ok"] = True
    once = build(tmp_path, text.format(kind="if_then_else"))
    tick(once)
    storage["/ok"] = False
    tick(once)
    assert leaf(once, "/Choice/Then").ticks == 2 and leaf(once, "/Choice/Else").ticks == 0
    storage["/ok"] = True
    reactive = build(tmp_path, text.format(kind="while_do_else"))
    tick(reactive)
    storage["/ok"] = False
    tick(reactive)
    then = leaf(reactive, "/Choice/Then")
    assert then.ticks == 1 and then.halts == 1 and leaf(reactive, "/Choice/Else").ticks == 1


def test_switch_picks_the_case_and_halts_the_last(tmp_path: Path) -> None:
    tree = build(
        tmp_path,
        """
        inputs: {mode: the mode}
        root:
          switch: ByMode
          value: mode
          cases: [GROUND, aerial]
          children:
            - {behaviour: Scripted, name: Drive, params: {script: [RUNNING]}}
            - {behaviour: Scripted, name: Fly, params: {script: [RUNNING]}}
            - {behaviour: Scripted, name: Other, params: {script: [FAILURE]}}
        """,
    )
    storage["/mode"] = Mode.GROUND
    tick(tree)
    storage["/mode"] = Mode.AERIAL
    tick(tree)
    storage["/mode"] = "unknown"
    assert tick(tree) == [Status.FAILURE]
    drive, fly = leaf(tree, "/ByMode/Drive"), leaf(tree, "/ByMode/Fly")
    assert (drive.ticks, drive.halts, fly.ticks, fly.halts) == (1, 1, 1, 1)
    [error] = errors(
        tmp_path, "root:\n  switch: S\n  value: '1'\n  cases: [1, 2]\n  children: [{behaviour: Scripted}]\n"
    )
    assert "a switch has 1 children" in error.message or "needs 2 cases" in error.message


def test_try_catch_runs_the_catch_then_fails(tmp_path: Path) -> None:
    tree = build(
        tmp_path,
        """
        root:
          try_catch: T
          children:
            - {behaviour: Scripted, name: A}
            - {behaviour: Scripted, name: B, params: {script: [FAILURE]}}
            - {behaviour: Scripted, name: Catch, params: {script: [RUNNING, SUCCESS]}}
        """,
    )
    assert tick(tree, 2) == [Status.RUNNING, Status.FAILURE]
    assert leaf(tree, "/T/Catch").ticks == 2


def test_pipeline_sequence_keeps_earlier_stages_ticking(tmp_path: Path) -> None:
    tree = build(
        tmp_path,
        """
        root:
          pipeline_sequence: P
          children:
            - {behaviour: Scripted, name: Plan, params: {script: [SUCCESS, RUNNING]}}
            - {behaviour: Scripted, name: Follow, params: {script: [RUNNING, RUNNING, SUCCESS]}}
        """,
    )
    assert tick(tree, 3) == [Status.RUNNING, Status.RUNNING, Status.SUCCESS]
    assert leaf(tree, "/P/Plan").ticks == 3 and leaf(tree, "/P/Follow").ticks == 3


def test_recovery_node_retries_after_a_recovery(tmp_path: Path) -> None:
    tree = build(
        tmp_path,
        """
        root:
          recovery: R
          retries: 2
          children:
            - {behaviour: Scripted, name: Nav, params: {script: [FAILURE, FAILURE, SUCCESS]}}
            - {behaviour: Scripted, name: Clear}
        """,
    )
    assert tick(tree, 3) == [Status.RUNNING, Status.RUNNING, Status.SUCCESS]
    assert leaf(tree, "/R/Clear").ticks == 2
    gives_up = build(
        tmp_path,
        "root:\n  recovery: R\n  retries: 1\n  children:\n"
        "    - {behaviour: Scripted, name: Nav, params: {script: [FAILURE]}}\n"
        "    - {behaviour: Scripted, name: Clear}\n",
    )
    assert tick(gives_up, 2) == [Status.RUNNING, Status.FAILURE]


def test_round_robin_starts_after_the_last_success(tmp_path: Path) -> None:
    tree = build(
        tmp_path,
        """
        root:
          round_robin: RR
          children:
            - {behaviour: Scripted, name: A, params: {script: [FAILURE]}}
            - {behaviour: Scripted, name: B}
            - {behaviour: Scripted, name: C}
        """,
    )
    assert tick(tree, 2) == [Status.SUCCESS, Status.SUCCESS]
    assert [leaf(tree, f"/RR/{n}").ticks for n in "ABC"] == [1, 1, 1]


def test_precondition_and_keep_running_until_failure(tmp_path: Path) -> None:
    tree = build(
        tmp_path,
        """
        inputs: {ready: flag}
        root:
          precondition: P
          if: ready
          else: RUNNING
          child:
            keep_running_until_failure: K
            child: {behaviour: Scripted, name: Loop, params: {script: [SUCCESS, SUCCESS, FAILURE]}}
        """,
    )
    storage["/ready"] = False
    assert tick(tree) == [Status.RUNNING]
    assert leaf(tree, "/P/K/Loop").ticks == 0
    storage["/ready"] = True
    assert tick(tree, 3) == [Status.RUNNING, Status.RUNNING, Status.FAILURE]


# --------------------------------------------------------------------------- typed and required ports


def typed_registry() -> Registry:
    registry = Registry()

    @register_behaviour("WriteCount", writes={"out": PortSpec("/count", type=int)}, registry=registry)
    class WriteCount(RecordingLeaf):
        """Writes a number."""

    @register_behaviour("ReadName", reads={"name": PortSpec("/count", type=str)}, registry=registry)
    class ReadName(RecordingLeaf):
        """Reads a string."""

    @register_behaviour(
        "NeedsTarget", reads={"target": PortSpec("target", "where to go", required=True)}, registry=registry
    )
    class NeedsTarget(RecordingLeaf):
        """Its port has no default."""

    return registry


def test_a_writer_and_a_reader_that_disagree_on_a_key_type(tmp_path: Path) -> None:
    registry = typed_registry()
    head = "root:\n  sequence: S\n  memory: true\n  children:\n"
    text = head + "    - behaviour: WriteCount\n    - behaviour: ReadName\n"
    [error] = validate_file(write(tmp_path, "t.yaml", text), registry=registry)
    assert error.line == 6 and error.node_path == "/S/ReadName"
    assert (
        "blackboard key '/count' is a str for port 'name' here, but an int for /S/WriteCount" in error.message
    )
    literal = head + "    - {set_blackboard: Set, key: '{/count}', value: 'x'}\n    - behaviour: WriteCount\n"
    [clash] = validate_file(write(tmp_path, "u.yaml", literal), registry=registry)
    assert "is an int for port 'out' here, but a str for /S/Set" in clash.message


def test_the_shipped_behaviours_ports_are_typed(tmp_path: Path) -> None:
    head = "inputs: {goals: g}\nroot:\n  sequence: S\n  memory: true\n  children:\n"
    wrong = head + "    - {set_blackboard: Set, key: '{/goal}', value: 'the door'}\n    - behaviour: FlyTo\n"
    [error] = validate_file(write(tmp_path, "t.yaml", wrong))
    assert error.node_path == "/S/FlyTo" and (
        "blackboard key '/goal' is a tuple for port 'target' here, but a str for /S/Set" in error.message
    )
    mode = (
        "inputs: {goals: g, goal: g, odometry: o}\n"
        + head.split("\n", 1)[1]
        + "    - {set_blackboard: Set, key: '{/mode}', value: 'ground'}\n    - behaviour: AllGoalsReached\n"
    )
    [clash] = validate_file(write(tmp_path, "u.yaml", mode))
    assert "'/mode' is a Mode for port 'robot_mode' here, but a str" in clash.message
    literal = head + "    - behaviour: FlyTo\n      ports: {target: [4.0, 0.5]}\n"
    assert validate_file(write(tmp_path, "v.yaml", literal)) == [], "a literal (x, y) list fits a tuple"


def test_a_required_port_must_be_mapped(tmp_path: Path) -> None:
    registry = typed_registry()
    [error] = validate_file(write(tmp_path, "t.yaml", "root:\n  behaviour: NeedsTarget\n"), registry=registry)
    assert error.message == "behaviour 'NeedsTarget' needs port 'target' mapped"
    ok = "inputs: {goal: g}\nroot:\n  behaviour: NeedsTarget\n  ports: {target: '{goal}'}\n"
    assert validate_file(write(tmp_path, "u.yaml", ok), registry=registry) == []


def test_distance_controller_ticks_the_child_after_the_robot_moved(tmp_path: Path) -> None:
    tree = build(
        tmp_path,
        """
        inputs: {odometry: the pose}
        root:
          distance_controller: Replan
          distance_m: 1.0
          child: {behaviour: Scripted, name: Plan}
        """,
    )
    assert tree.nodes["/Replan"].params["pose"] == "/odometry"
    plan = leaf(tree, "/Replan/Plan")
    for x in (0.0, 0.5, 0.9, 1.0, 1.5, 2.0):
        storage["/odometry"] = (x, 0.0)
        assert tick(tree) == [Status.SUCCESS]
    assert plan.ticks == 3, "at 0 m, then at 1.0 m and 2.0 m"
    storage.pop("/odometry")
    assert tick(tree) == [Status.FAILURE] and tree.root.feedback_message == "no pose at '/odometry'"


def test_the_json_schema_knows_the_new_nodes_and_conditions() -> None:
    import jsonschema
    import yaml

    from m4bt.tree.schema import tree_schema

    validator = jsonschema.Draft202012Validator(tree_schema(REGISTRY))
    good = yaml.safe_load(EVERY_KIND_FOR_SCHEMA)
    assert list(validator.iter_errors(good)) == []
    bad = {"root": {"script": "S"}}
    assert list(validator.iter_errors(bad)), "a script needs code"


EVERY_KIND_FOR_SCHEMA = """
root:
  sequence: S
  memory: true
  children:
    - {script: A, code: "x := 1", _onSuccess: "y := 2"}
    - {script_condition: B, code: "x > 0"}
    - {set_blackboard: C, key: "{z}", value: [1, 2]}
    - {wait: D, seconds: 1}
    - switch: E
      value: x
      cases: [1]
      children: [{behaviour: Scripted, _skipIf: "!y"}, {behaviour: Scripted, name: Other}]
    - distance_controller: F
      distance_m: 0.5
      child: {behaviour: Scripted}
"""


def test_literal_values_on_input_ports(tmp_path: Path) -> None:
    from m4bt.tree.xml_export import tree_to_xml, tree_to_yaml

    registry = typed_registry()

    @register_behaviour("Tolerance", reads={"tolerance": PortSpec("/tol", type=float)}, registry=registry)
    class Tolerance(RecordingLeaf):
        """Reads a float."""

    text = (
        "root:\n  sequence: S\n  memory: true\n  children:\n"
        "    - {behaviour: Tolerance, ports: {tolerance: 0.3}}\n"
        "    - {behaviour: NeedsTarget, ports: {target: [1.0, 2.0]}}\n"
    )
    tree = load_tree(write(tmp_path, "t.yaml", text), registry=registry, clock=ManualClock())
    key = tree.nodes["/S/Tolerance"].ports["tolerance"]
    assert tree.literals[key] == 0.3 and tree.initial_values({"/g": 1}) == {**tree.literals, "/g": 1}
    for exported, name in ((tree_to_xml(tree), "t.xml"), (tree_to_yaml(tree), "t2.yaml")):
        again = load_tree(write(tmp_path, name, exported), registry=registry, clock=ManualClock())
        assert again.literals == tree.literals
    wrong = text.replace("tolerance: 0.3", "tolerance: fast")
    [error] = validate_file(write(tmp_path, "u.yaml", wrong), registry=registry)
    assert "is a float for port 'tolerance' here, but a str for /S/Tolerance" in error.message
    written = "root:\n  behaviour: WriteCount\n  ports: {out: 3}\n"
    [error] = validate_file(write(tmp_path, "v.yaml", written), registry=registry)
    assert error.message == "port 'out' must be a blackboard reference, found 3"
    assert "the behaviour writes this port" in error.expected


def test_the_harness_writes_literal_ports_before_the_first_tick(tmp_path: Path) -> None:
    from m4bt import testing

    path = write(tmp_path, "t.yaml", "root:\n  behaviour: FlyTo\n  ports: {target: [3.0, 4.0]}\n")
    tree = testing.load(path, substitute={"FlyTo": testing.script(testing.SUCCESS)})
    tree.tick()
    key = tree.loaded.nodes["/FlyTo"].ports["target"] if tree.loaded else ""
    assert tree.blackboard(key) == [3.0, 4.0]


def test_scripts_are_capped_in_length_and_nesting() -> None:
    from m4bt.tree.script import MAX_SCRIPT_CHARS, MAX_SCRIPT_DEPTH

    with pytest.raises(ScriptError, match="longer than"):
        compile_script("x" * (MAX_SCRIPT_CHARS + 1))
    with pytest.raises(ScriptError, match="nested deeper than"):
        compile_script("(" * (MAX_SCRIPT_DEPTH + 1) + "1" + ")" * (MAX_SCRIPT_DEPTH + 1))
    with pytest.raises(ScriptError, match="nested deeper than"):
        compile_script("!" * (MAX_SCRIPT_DEPTH + 1) + "true")


def test_show_describes_the_new_nodes(tmp_path: Path) -> None:
    from m4bt.tree.render import text_tree

    tree = build(
        tmp_path,
        """
        root:
          sequence: S
          memory: true
          children:
            - {wait: W, seconds: 0.5}
            - {script: Set, code: "x := 1", _post: "y := 2"}
        """,
    )
    drawn = text_tree(tree, style="ascii")
    assert "W  [wait 0.5 s]" in drawn
    assert "Set  [script: @x := 1 _post(@y := 2)]" in drawn


# --------------------------------------------------------------------------- SKIPPED (BT.CPP's fifth status)


def test_a_fallback_passes_over_a_skipped_child(tmp_path: Path) -> None:
    tree = build(
        tmp_path,
        """
        root:
          selector: F
          memory: false
          children:
            - {behaviour: Scripted, name: Skipped, _skipIf: "true"}
            - {behaviour: Scripted, name: Next, params: {script: [RUNNING, SUCCESS]}}
        """,
    )
    assert tick(tree, 2) == [Status.RUNNING, Status.SUCCESS], "a skipped child neither ends nor blocks it"
    assert leaf(tree, "/F/Skipped").ticks == 0 and leaf(tree, "/F/Next").ticks == 2
    assert not is_skipped(tree.root), "a fallback whose child succeeded is not skipped"


def test_a_fallback_with_memory_passes_over_a_skipped_child_and_keeps_its_place(tmp_path: Path) -> None:
    tree = build(
        tmp_path,
        """
        root:
          selector: F
          memory: true
          children:
            - {behaviour: Scripted, name: First, params: {script: [FAILURE]}}
            - {behaviour: Scripted, name: Skipped, _skipIf: "true"}
            - {behaviour: Scripted, name: Last, params: {script: [RUNNING, RUNNING, SUCCESS]}}
        """,
    )
    assert tick(tree, 3) == [Status.RUNNING, Status.RUNNING, Status.SUCCESS]
    assert leaf(tree, "/F/First").ticks == 1, "with memory the failed child is not ticked again"
    assert leaf(tree, "/F/Last").ticks == 3


def test_skipped_children_and_failures_fail_a_fallback_and_all_skipped_skip_it(tmp_path: Path) -> None:
    tree = build(
        tmp_path,
        """
        inputs: {skip_all: "skip every branch"}
        root:
          sequence: S
          memory: false
          children:
            - selector: Branches
              memory: false
              children:
                - {behaviour: Scripted, name: A, _skipIf: "true"}
                - {behaviour: Scripted, name: B, _skipIf: "skip_all", params: {script: [FAILURE]}}
            - {behaviour: Scripted, name: After}
        """,
    )
    storage["/skip_all"] = False
    assert tick(tree) == [Status.FAILURE], "one failed, one skipped: the fallback fails"
    assert leaf(tree, "/S/After").ticks == 0
    storage["/skip_all"] = True
    assert tick(tree) == [Status.SUCCESS], "every branch skipped: the fallback is skipped, the rest runs"
    assert is_skipped(tree.nodes["/S/Branches"].behaviour) and not is_skipped(tree.root)
    assert leaf(tree, "/S/After").ticks == 1


def test_a_sequence_of_skipped_children_is_skipped_and_its_fallback_goes_on(tmp_path: Path) -> None:
    tree = build(
        tmp_path,
        """
        root:
          selector: F
          memory: false
          children:
            - sequence: Skipped
              memory: true
              children:
                - {behaviour: Scripted, name: A, _skipIf: "true"}
                - {behaviour: Scripted, name: B, _skipIf: "true"}
            - {behaviour: Scripted, name: Fallen, params: {script: [SUCCESS]}}
        """,
    )
    assert tick(tree) == [Status.SUCCESS]
    assert leaf(tree, "/F/Fallen").ticks == 1, "a skip taken as a success would end the fallback here"


def test_a_decorator_passes_a_skipped_child_on_unmapped(tmp_path: Path) -> None:
    tree = build(
        tmp_path,
        """
        root:
          sequence: S
          memory: false
          children:
            - inverter: Not
              child: {behaviour: Scripted, name: Skipped, _skipIf: "true"}
            - {behaviour: Scripted, name: After}
        """,
    )
    assert tick(tree) == [Status.SUCCESS], "an inverter over a skipped child is skipped, not FAILURE"
    assert is_skipped(tree.nodes["/S/Not"].behaviour)
    assert leaf(tree, "/S/After").ticks == 1


def test_a_node_skipped_by_while_is_skipped_for_its_fallback(tmp_path: Path) -> None:
    tree = build(
        tmp_path,
        """
        inputs: {go: "keep going"}
        root:
          selector: F
          memory: false
          children:
            - {behaviour: Scripted, name: Work, _while: "go", params: {script: [RUNNING]}}
            - {behaviour: Scripted, name: Instead, params: {script: [RUNNING]}}
        """,
    )
    storage["/go"] = True
    assert tick(tree) == [Status.RUNNING] and leaf(tree, "/F/Instead").ticks == 0
    storage["/go"] = False
    assert tick(tree) == [Status.RUNNING]
    assert leaf(tree, "/F/Work").halts == 1 and leaf(tree, "/F/Instead").ticks == 1


def test_the_event_log_the_groot2_statuses_and_an_xml_fallback_show_skipped(tmp_path: Path) -> None:
    path = write(
        tmp_path,
        "t.xml",
        """<root BTCPP_format="4" main_tree_to_execute="Main">
          <BehaviorTree ID="Main">
            <ReactiveFallback>
              <Scripted name="Skipped" _skipIf="true"/>
              <Scripted name="Next"/>
            </ReactiveFallback>
          </BehaviorTree>
        </root>""",
    )
    clock = ManualClock()
    tree = load_tree(path, registry=REGISTRY, clock=clock)
    events = EventLog(clock)
    runner = TreeRunner(tree.root, events)
    assert runner.tick() == Status.SUCCESS
    assert leaf(tree, "/Main/Next").ticks == 1, "the XML fallback passes over the skipped child too"
    news = {event.node: event.new for event in events.events if event.kind == "status"}
    assert news["/Main/Skipped"] == "SKIPPED" and news["/Main/Next"] == "SUCCESS"
    index = TreeIndex(tree.root, runner.paths)
    codes = dict(index.statuses())
    assert codes[index.uid_of_path["/Main/Skipped"]] == 4 and codes[index.uid_of_path["/Main/Next"]] == 2
