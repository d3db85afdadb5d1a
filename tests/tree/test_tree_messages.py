"""Error messages name the validated file and the real fault; missions and --trees-root widen
the trees folder."""

from __future__ import annotations

from pathlib import Path

import pytest

from m4bt.executive.mission import load_mission, validate_mission
from m4bt.tree import TreeError, validate_file
from m4bt.tree.commands import validate_main
from tests.tree.tree_testing import REGISTRY, write


def errors_of(path: Path, **kwargs: object) -> list[TreeError]:
    return validate_file(path, registry=REGISTRY, **kwargs)  # type: ignore[arg-type]


def test_an_instance_that_does_not_remap_an_input_is_blamed_not_the_subtree(tmp_path: Path) -> None:
    write(tmp_path, "sub.yaml", "inputs: {inp: 'what to read'}\nroot:\n  behaviour: Consume\n")
    path = write(tmp_path, "t.yaml", "subtrees:\n  Sub: {file: sub.yaml}\nroot:\n  subtree: Sub\n")
    errors = errors_of(path)
    assert len(errors) == 1, errors
    error = errors[0]
    assert (error.file, error.line, error.column) == (str(path), 4, 3)
    assert "does not remap" in error.message and "'inp'" in error.message
    assert 'ports: {inp: "{key}"}' in error.expected
    remapped = write(
        tmp_path,
        "u.yaml",
        """
        root:
          sequence: M
          memory: true
          children:
            - behaviour: Produce
            - subtree: Sub
              ports: {inp: "{out}"}
        subtrees:
          Sub: {file: sub.yaml}
        """,
    )
    assert errors_of(remapped) == []


@pytest.mark.parametrize(
    ("written", "suggested", "how"),
    [
        ("fallback", "selector", "selector"),
        ("ReactiveSequence", "sequence", "sequence (memory: false)"),
        ("Fallback", "selector", "selector (memory: true)"),
        ("ReactiveFallback", "selector", "selector (memory: false)"),
        ("RetryUntilSuccessful", "retry", "retry"),
        ("ForceSuccess", "failure_is_success", "failure_is_success"),
    ],
)
def test_btcpp_node_names_get_the_m4bt_kind(tmp_path: Path, written: str, suggested: str, how: str) -> None:
    path = write(tmp_path, "t.yaml", f"root:\n  {written}: X\n  children: [{{behaviour: Scripted}}]\n")
    [error] = errors_of(path)
    assert error.suggestions == (suggested,)
    assert f"in m4bt it is {how}" in error.message


def test_a_bad_param_is_shown_as_yaml_and_lists_the_choices(tmp_path: Path) -> None:
    path = write(
        tmp_path, "t.yaml", "inputs: {inp: ''}\nroot:\n  behaviour: Consume\n  params: {mode: true}\n"
    )
    [error] = errors_of(path)
    assert error.message == "parameter 'mode' has the wrong type: true"
    assert "one of fast, slow" in error.expected


def test_the_trees_folder_is_named_even_when_it_is_the_working_directory(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    write(tmp_path, "elsewhere.yaml", "root:\n  behaviour: Scripted\n")
    write(
        tmp_path,
        "trees/t.yaml",
        """
        subtrees:
          X: {file: ../elsewhere.yaml}
        root:
          sequence: M
          memory: true
          children: [{subtree: X}, {subtree: X, name: Y}, {subtree: X, name: Z}]
        """,
    )
    monkeypatch.chdir(tmp_path / "trees")
    errors = errors_of(Path("t.yaml"))
    assert len(errors) == 1, "one include line, one error, however many instances"
    assert str(tmp_path / "trees") in errors[0].message
    assert "inside ." not in str(errors[0])


def test_a_failed_plugin_import_is_named_where_its_behaviour_is_unknown(tmp_path: Path) -> None:
    path = write(tmp_path, "t.yaml", "plugins: [no_such_plugin_module]\nroot:\n  behaviour: PluginLeaf\n")
    errors = errors_of(path)
    assert [error.line for error in errors] == [1, 3]
    assert "'no_such_plugin_module' failed to import" in errors[1].message


def test_children_written_as_a_mapping(tmp_path: Path) -> None:
    path = write(
        tmp_path,
        "t.yaml",
        "root:\n  sequence: S\n  memory: true\n  children:\n    a: {behaviour: Scripted}\n",
    )
    [error] = errors_of(path)
    assert error.message == "'children' of a sequence is a mapping, not a list"
    assert "needs at least one child" not in str(error)


def two_folder_mission(tmp_path: Path, trees_root: str = "") -> Path:
    write(tmp_path, "shared/stop.yaml", "root:\n  behaviour: StopRobot\n")
    write(
        tmp_path,
        "trees/main.yaml",
        """
        inputs: {goals: the goals}
        subtrees:
          Stop: {file: ../shared/stop.yaml}
        root:
          sequence: Mission
          memory: true
          children: [{behaviour: NextGoal}, {subtree: Stop}]
        """,
    )
    root_line = f"trees_root: {trees_root}\n" if trees_root else ""
    return write(
        tmp_path, "missions/m.yaml", f"tree: ../trees/main.yaml\n{root_line}backend: ros\ngoals: [[1, 2]]\n"
    )


def test_a_mission_tree_may_include_from_its_trees_root(tmp_path: Path) -> None:
    narrow = two_folder_mission(tmp_path)
    assert any("outside the trees folder" in str(error) for error in validate_mission(narrow))
    assert validate_mission(narrow, trees_root=tmp_path) == [], "--trees-root reaches the mission's tree"
    wide = two_folder_mission(tmp_path, trees_root="..")
    assert load_mission(wide).trees_root == tmp_path / "missions" / ".."
    assert validate_mission(wide) == []
    assert validate_main(["--trees-root", str(tmp_path), str(narrow)]) == 0


def test_a_mission_trees_root_that_is_no_folder(tmp_path: Path) -> None:
    errors = validate_mission(two_folder_mission(tmp_path, trees_root="nowhere"))
    assert [error.line for error in errors] == [2]
    assert "trees_root 'nowhere' is not a folder" in errors[0].message


def test_a_yaml_instance_port_of_the_same_name(tmp_path: Path) -> None:
    write(tmp_path, "sub.yaml", "inputs: {inp: 'what to read'}\nroot:\n  behaviour: Consume\n")
    path = write(
        tmp_path,
        "t.yaml",
        """
        inputs: {inp: outer}
        subtrees:
          Sub: {file: sub.yaml}
        root:
          subtree: Sub
          ports: {inp: "{=}"}
        """,
    )
    from m4bt.tree import load_tree

    assert load_tree(path, registry=REGISTRY).nodes["/Sub"].ports == {"inp": "/inp"}
