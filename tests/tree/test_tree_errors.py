"""Every kind of bad tree file gives a clear error with file, line and column."""

from __future__ import annotations

from pathlib import Path

import pytest

from m4bt.tree import TreeError, TreeLoadError, load_tree, validate_file
from tests.tree.tree_testing import REGISTRY, write


def errors_of(path: Path, **kwargs: object) -> list[TreeError]:
    return validate_file(path, registry=REGISTRY, **kwargs)  # type: ignore[arg-type]


def only_error(path: Path, *, in_file: Path | None = None, **kwargs: object) -> TreeError:
    """The one error of ``path``, which must lie in ``in_file`` (default: ``path``)."""
    errors = errors_of(path, **kwargs)
    assert len(errors) == 1, "\n".join(map(str, errors))
    assert errors[0].file == str(in_file or path)
    return errors[0]


def test_yaml_syntax_error_names_line_and_column(tmp_path: Path) -> None:
    path = write(tmp_path, "t.yaml", "root:\n  sequence: Main\n  memory: [true\n")
    error = only_error(path)
    assert error.message.startswith("YAML syntax error")
    assert (error.line, error.column) == (4, 1)


def test_unbalanced_indentation_is_a_syntax_error(tmp_path: Path) -> None:
    path = write(tmp_path, "t.yaml", "root:\n  sequence: Main\n memory: true\n")
    error = only_error(path)
    assert "YAML syntax error" in error.message
    assert error.line == 3


def test_tab_in_indentation(tmp_path: Path) -> None:
    path = write(tmp_path, "t.yaml", "root:\n  sequence: Main\n\tmemory: true\n")
    error = only_error(path)
    assert (error.line, error.column) == (3, 1)
    assert error.message == "tab character in indentation"
    assert "spaces" in error.expected


def test_duplicate_key_names_both_lines(tmp_path: Path) -> None:
    path = write(
        tmp_path,
        "t.yaml",
        """
        root:
          sequence: Main
          memory: true
          children:
            - behaviour: Scripted
          memory: false
        """,
    )
    error = only_error(path)
    assert (error.line, error.column) == (6, 3)
    assert error.message == "duplicate key 'memory' (first at line 3)"


def test_empty_file(tmp_path: Path) -> None:
    path = write(tmp_path, "t.yaml", "# nothing here\n")
    error = only_error(path)
    assert (error.line, error.message) == (1, "empty tree file")


def test_top_level_must_be_a_mapping(tmp_path: Path) -> None:
    path = write(tmp_path, "t.yaml", "- sequence: Main\n- selector: Other\n")
    error = only_error(path)
    assert error.line == 1
    assert error.message == "the top level of a tree file must be a mapping"
    assert error.found == "YamlList"


def test_missing_file(tmp_path: Path) -> None:
    error = only_error(tmp_path / "nope.yaml")
    assert error.message == "tree file not found"


def test_unknown_node_type_suggests_the_kind(tmp_path: Path) -> None:
    path = write(
        tmp_path,
        "t.yaml",
        """
        root:
          sequence: Main
          memory: true
          children:
            - sequnce: Inner
              memory: true
        """,
    )
    error = only_error(path)
    assert (error.line, error.column) == (5, 7)
    assert error.node_path == "/Main"
    assert error.message == "unknown node type 'sequnce'"
    assert error.suggestions == ("sequence",)


def test_unknown_behaviour_message_and_suggestion(tmp_path: Path) -> None:
    path = write(
        tmp_path,
        "t.yaml",
        """
        root:
          sequence: Mission
          memory: true
          children:
            - behaviour: ComputeGroundPth
              name: Plan
        """,
    )
    error = only_error(path)
    assert str(error) == (
        f"{path}:5:18: /Mission/Plan: unknown behaviour 'ComputeGroundPth' "
        "(expected a registered behaviour name; did you mean ComputeGroundPath?)"
    )


def test_unknown_parameter_suggests_the_declared_one(tmp_path: Path) -> None:
    path = write(
        tmp_path, "t.yaml", "inputs: {inp: ''}\nroot:\n  behaviour: Consume\n  params: {gian: 2.0}\n"
    )
    error = only_error(path)
    assert (error.line, error.column) == (4, 12)
    assert error.message == "unknown parameter 'gian' of behaviour 'Consume'"
    assert error.suggestions == ("gain",)


@pytest.mark.parametrize(
    ("value", "message"),
    [
        ("fast", "parameter 'gain' has the wrong type: 'fast'"),
        ("true", "parameter 'gain' has the wrong type: true"),  # as YAML writes it
        ("[1, 2]", "parameter 'gain' has the wrong type: [1, 2]"),
    ],
)
def test_mistyped_parameter(tmp_path: Path, value: str, message: str) -> None:
    path = write(
        tmp_path, "t.yaml", f"inputs: {{inp: ''}}\nroot:\n  behaviour: Consume\n  params: {{gain: {value}}}\n"
    )
    error = only_error(path)
    assert error.line == 4
    assert error.message == message
    assert error.expected == "a number (a length in m)"


def test_int_is_accepted_for_a_float_and_converted(tmp_path: Path) -> None:
    path = write(tmp_path, "t.yaml", "inputs: {inp: ''}\nroot:\n  behaviour: Consume\n  params: {gain: 2}\n")
    tree = load_tree(path, registry=REGISTRY)
    gain = tree.nodes["/Consume"].params["gain"]
    assert gain == 2.0 and isinstance(gain, float)


def test_bool_is_not_an_int(tmp_path: Path) -> None:
    path = write(tmp_path, "t.yaml", "root:\n  behaviour: NeedsCount\n  params: {count: yes}\n")
    error = only_error(path)
    assert error.message == "parameter 'count' has the wrong type: true"
    assert error.expected.startswith("an integer")


def test_value_outside_choices(tmp_path: Path) -> None:
    path = write(
        tmp_path, "t.yaml", "inputs: {inp: ''}\nroot:\n  behaviour: Consume\n  params: {mode: slwo}\n"
    )
    error = only_error(path)
    assert error.message == "parameter 'mode' is 'slwo'"
    assert error.expected == "one of fast, slow"
    assert error.suggestions == ("slow",)


def test_missing_required_parameter(tmp_path: Path) -> None:
    path = write(
        tmp_path, "t.yaml", "root:\n  sequence: S\n  memory: true\n  children:\n    - behaviour: NeedsCount\n"
    )
    error = only_error(path)
    assert (error.line, error.column) == (5, 7)
    assert error.node_path == "/S/NeedsCount"
    assert error.message == "behaviour 'NeedsCount' needs parameter 'count'"


@pytest.mark.parametrize("children", ["", "  children: []\n"])
def test_composite_without_children(tmp_path: Path, children: str) -> None:
    path = write(tmp_path, "t.yaml", "root:\n  selector: Pick\n  memory: false\n" + children)
    error = only_error(path)
    assert error.node_path == "/Pick"
    assert error.message == "a selector needs at least one child"
    assert error.line == (1 + 1 if not children else 4)


def test_memory_is_required(tmp_path: Path) -> None:
    path = write(tmp_path, "t.yaml", "root:\n  sequence: S\n  children:\n    - behaviour: Scripted\n")
    error = only_error(path)
    assert error.message == "a sequence needs 'memory'"
    assert error.line == 2


def test_decorator_with_two_children(tmp_path: Path) -> None:
    path = write(
        tmp_path,
        "t.yaml",
        """
        root:
          inverter: Not
          children:
            - behaviour: Scripted
            - behaviour: Scripted
        """,
    )
    error = only_error(path)
    assert (error.line, error.column) == (3, 3)
    assert error.message == "an inverter decorates exactly one child, found 'children' with 2"
    assert error.expected == "'child:' with one node"


def test_decorator_child_given_as_a_list(tmp_path: Path) -> None:
    path = write(
        tmp_path,
        "t.yaml",
        "root:\n  retry: R\n  attempts: 2\n  child:\n    - behaviour: Scripted\n    - behaviour: Scripted\n",
    )
    error = only_error(path)
    assert error.line == 5
    assert error.message == "a retry decorates exactly one child, found a list of 2"


def test_decorator_argument_checked(tmp_path: Path) -> None:
    path = write(tmp_path, "t.yaml", "root:\n  timeout: T\n  seconds: 0\n  child:\n    behaviour: Scripted\n")
    error = only_error(path)
    assert (error.line, error.message, error.expected) == (3, "'seconds' of a timeout is 0.0", "more than 0")


def test_include_cycle_prints_the_chain(tmp_path: Path) -> None:
    a = write(tmp_path, "a.yaml", "subtrees:\n  B: {file: b.yaml}\nroot:\n  subtree: B\n")
    write(tmp_path, "b.yaml", "subtrees:\n  A: {file: a.yaml}\nroot:\n  subtree: A\n")
    errors = errors_of(a)
    assert len(errors) == 1, errors
    error = errors[0]
    assert error.file == str(tmp_path / "b.yaml")
    assert (error.line, error.column) == (2, 13)
    assert error.message == (
        f"include cycle: {a} -> {a}#B -> {tmp_path / 'b.yaml'} -> {tmp_path / 'b.yaml'}#A -> {a}"
    )


def test_subtree_that_contains_itself(tmp_path: Path) -> None:
    path = write(
        tmp_path,
        "t.yaml",
        """
        subtrees:
          Loop:
            root:
              sequence: L
              memory: true
              children:
                - subtree: Loop
        root:
          subtree: Loop
        """,
    )
    errors = errors_of(path)
    assert len(errors) == 1, errors
    assert errors[0].line == 7
    assert errors[0].message == f"subtree cycle: {path}#Loop -> {path}#Loop"


def test_include_outside_the_trees_folder_is_refused(tmp_path: Path) -> None:
    write(tmp_path, "elsewhere.yaml", "root:\n  behaviour: Scripted\n")
    path = write(tmp_path, "trees/t.yaml", "subtrees:\n  X: {file: ../elsewhere.yaml}\nroot:\n  subtree: X\n")
    error = only_error(path)
    assert (error.line, error.column) == (2, 13)
    assert error.message == (
        f"include '../elsewhere.yaml' is outside the trees folder {(tmp_path / 'trees').resolve()}"
    )
    assert error.found == str(tmp_path / "elsewhere.yaml")


def test_trees_root_can_widen_the_folder(tmp_path: Path) -> None:
    write(tmp_path, "elsewhere.yaml", "root:\n  behaviour: Scripted\n")
    path = write(tmp_path, "trees/t.yaml", "subtrees:\n  X: {file: ../elsewhere.yaml}\nroot:\n  subtree: X\n")
    assert errors_of(path, trees_root=tmp_path) == []


def test_missing_include(tmp_path: Path) -> None:
    path = write(tmp_path, "t.yaml", "subtrees:\n  X:\n    file: gone.yaml\nroot:\n  subtree: X\n")
    error = only_error(path)
    assert (error.line, error.column) == (3, 11)
    assert error.message == "included file 'gone.yaml' not found"


def test_errors_inside_an_included_file_point_into_it(tmp_path: Path) -> None:
    path = write(tmp_path, "t.yaml", "subtrees:\n  X: {file: sub.yaml}\nroot:\n  subtree: X\n")
    write(tmp_path, "sub.yaml", "root:\n  behaviour: Scripted\n  params: {scrpt: [FAILURE]}\n")
    error = only_error(path, in_file=tmp_path / "sub.yaml")
    assert error.line == 3
    assert error.suggestions == ("script",)


def test_unknown_subtree_suggests(tmp_path: Path) -> None:
    path = write(
        tmp_path,
        "t.yaml",
        "subtrees:\n  Recover:\n    root: {behaviour: Scripted}\nroot:\n  subtree: Recovr\n",
    )
    error = only_error(path)
    assert (error.line, error.message, error.suggestions) == (5, "unknown subtree 'Recovr'", ("Recover",))


def test_read_key_that_nothing_writes(tmp_path: Path) -> None:
    path = write(
        tmp_path,
        "t.yaml",
        """
        root:
          sequence: S
          memory: true
          children:
            - behaviour: Produce
              ports: {out: "{goal}"}
            - behaviour: Consume
              ports: {inp: "{gaol}"}
        """,
    )
    error = only_error(path)
    assert (error.line, error.column) == (8, 20)
    assert error.node_path == "/S/Consume"
    assert error.message.startswith("blackboard key '/gaol' (port 'inp') is read, but no node writes it")
    assert error.suggestions == ("/goal",)


def test_supplied_and_input_keys_satisfy_reads(tmp_path: Path) -> None:
    leaf = 'root:\n  behaviour: Consume\n  ports: {inp: "{goal}"}\n'
    path = write(tmp_path, "t.yaml", leaf)
    assert len(errors_of(path)) == 1
    assert errors_of(path, supplied_keys=["goal"]) == []
    declared = write(tmp_path, "d.yaml", "inputs:\n  goal: the next goal (Pose2D)\n" + leaf)
    assert load_tree(declared, registry=REGISTRY).inputs == {"/goal": "the next goal (Pose2D)"}


def test_unquoted_key_reference_is_explained(tmp_path: Path) -> None:
    path = write(tmp_path, "t.yaml", "root:\n  behaviour: Produce\n  ports:\n    out: {goal}\n")
    error = only_error(path)
    assert error.line == 4
    assert error.message == "port 'out' {goal} was read by YAML as a mapping"
    assert error.expected == 'a quoted reference: "{goal}"'


def test_key_reference_without_braces(tmp_path: Path) -> None:
    path = write(tmp_path, "t.yaml", "root:\n  behaviour: Produce\n  ports:\n    out: goal\n")
    error = only_error(path)
    assert error.message == "port 'out' must be a blackboard reference, found 'goal'"


def test_unknown_port(tmp_path: Path) -> None:
    path = write(tmp_path, "t.yaml", 'root:\n  behaviour: Produce\n  ports:\n    outt: "{x}"\n')
    error = only_error(path)
    assert (error.line, error.message, error.suggestions) == (
        4,
        "unknown port 'outt' of behaviour 'Produce'",
        ("out",),
    )


def test_missing_plugin_module(tmp_path: Path) -> None:
    path = write(
        tmp_path, "t.yaml", "plugins:\n  - m4bt_no_such_plugin.behaviours\nroot:\n  behaviour: Scripted\n"
    )
    error = only_error(path)
    assert (error.line, error.column) == (2, 5)
    assert error.message == "plugin module 'm4bt_no_such_plugin.behaviours' not found"


def test_plugin_name_that_is_not_a_module_name(tmp_path: Path) -> None:
    path = write(tmp_path, "t.yaml", "plugins: ['../evil.py']\nroot:\n  behaviour: Scripted\n")
    error = only_error(path)
    assert error.message == "invalid plugin module name '../evil.py'"


def test_unknown_top_level_key(tmp_path: Path) -> None:
    path = write(tmp_path, "t.yaml", "parameter: {a: 1}\nroot:\n  behaviour: Scripted\n")
    error = only_error(path)
    assert (error.line, error.suggestions) == (1, ("parameters",))


def test_mission_file_is_not_a_tree_file(tmp_path: Path) -> None:
    path = write(tmp_path, "m.yaml", "tree: ../trees/default.yaml\n")
    error = only_error(path)
    assert error.message == "this is a mission file ('tree:' at the top level), not a tree file"


def test_all_errors_are_reported_together_in_line_order(tmp_path: Path) -> None:
    path = write(
        tmp_path,
        "t.yaml",
        """
        root:
          sequence: Main
          memory: true
          children:
            - behaviour: ComputeGroundPth
            - behaviour: Consume
              params: {gain: fast, mood: slow}
            - retry: R
              attempts: 0
              child: {behaviour: Scripted}
            - inverter:
        """,
    )
    errors = errors_of(path)
    assert [(error.line, error.message) for error in errors] == [
        (5, "unknown behaviour 'ComputeGroundPth'"),
        (7, "parameter 'gain' has the wrong type: 'fast'"),
        (7, "unknown parameter 'mood' of behaviour 'Consume'"),
        (9, "'attempts' of a retry is 0"),
        (11, "an inverter needs 'child'"),
    ]
    with pytest.raises(TreeLoadError) as raised:
        load_tree(path, registry=REGISTRY)
    assert raised.value.errors == errors
    assert str(raised.value).count("\n") == len(errors) - 1
