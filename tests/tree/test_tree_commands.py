"""``m4bt validate``, ``show`` and ``schema``: exit codes, output, and never a traceback."""

from __future__ import annotations

import importlib
import json
import os
import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import jsonschema
import pytest
import yaml

from m4bt.tree import DEFAULT_REGISTRY, Registry
from m4bt.tree.commands import schema_main, show_main, validate_main
from m4bt.tree.grammar import BEHAVIOUR_DOC
from m4bt.tree.schema import tree_schema
from tests.tree.tree_testing import REGISTRY, write

WORKTREE = Path(__file__).resolve().parents[2]

PLUGIN = """
import py_trees
from m4bt.tree import ParamSpec, PortSpec, register_behaviour


@register_behaviour(
    "CliProduce",
    params={"rate_hz": ParamSpec(float, 1.0, unit="Hz"), "mode": ParamSpec(str, "a", choices=("a", "b"))},
    writes={"out": PortSpec("out")},
)
class CliProduce(py_trees.behaviour.Behaviour):
    def __init__(self, name, params, ports, context):
        super().__init__(name)
        raise RuntimeError("needs a service")  # show and validate must not need one

    def update(self):
        return py_trees.common.Status.SUCCESS


@register_behaviour("CliConsume", params={"count": ParamSpec(int)}, reads={"inp": PortSpec("inp")})
class CliConsume(CliProduce):
    pass
"""

GOOD_TREE = """
plugins: [m4bt_cli_test_plugin]
parameters: {rate_hz: 2.0}
root:
  sequence: Main
  memory: true
  children:
    - rate_limiter: Limit
      hz: ${rate_hz}
      child:
        behaviour: CliProduce
        ports: {out: "{data}"}
    - behaviour: CliConsume
      name: Use "it"
      params: {count: 2}
      ports: {inp: "{data}"}
"""

USES_PLUGIN = "plugins: [m4bt_cli_test_plugin]\n"
BAD_FILES = {
    "syntax.yaml": "root:\n  sequence: [a\n",
    "tabs.yaml": "root:\n\tsequence: S\n",
    "duplicate.yaml": "root: {behaviour: Scripted}\nroot: {behaviour: Scripted}\n",
    "empty.yaml": "",
    "list.yaml": "- a\n",
    "unknown_type.yaml": "root:\n  sequnce: S\n",
    "unknown_param.yaml": f"{USES_PLUGIN}root:\n  behaviour: CliProduce\n  params: {{rate: 1}}\n",
    "mistyped_param.yaml": f"{USES_PLUGIN}root:\n  behaviour: CliProduce\n  params: {{rate_hz: x}}\n",
    "no_children.yaml": "root:\n  sequence: S\n  memory: true\n",
    "two_children.yaml": "root:\n  inverter: I\n  children: [{sequence: A}, {sequence: B}]\n",
    "cycle.yaml": "subtrees:\n  Me: {file: cycle.yaml}\nroot:\n  subtree: Me\n",
    "outside.yaml": "subtrees:\n  X: {file: ../../x.yaml}\nroot:\n  subtree: X\n",
    "missing_include.yaml": "subtrees:\n  X: {file: gone.yaml}\nroot:\n  subtree: X\n",
    "unresolved_key.yaml": f"{USES_PLUGIN}root:\n  behaviour: CliConsume\n"
    "  params: {count: 1}\n  ports: {inp: '{nowhere}'}\n",
    "missing_plugin.yaml": "plugins: [m4bt_no_such_module]\nroot:\n  sequence: S\n  memory: true\n"
    "  children: [{sequence: T, memory: true, children: []}]\n",
    "mission.yaml": "tree: somewhere.yaml\n",
}


@pytest.fixture
def files(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[Path]:
    """The tree files, with the test plugin beside them; its behaviours leave the registry after."""
    trees = tmp_path / "trees"
    write(trees, "good.yaml", GOOD_TREE)
    (trees / "m4bt_cli_test_plugin.py").write_text(PLUGIN)
    for name, text in BAD_FILES.items():
        (trees / name).write_text(text)
    importlib.import_module("m4bt.behaviours")  # the built-ins belong in the registry that stays
    monkeypatch.setattr(DEFAULT_REGISTRY, "_specs", dict(DEFAULT_REGISTRY._specs))
    yield trees
    for key in [key for key in sys.modules if key.startswith("m4bt_plugin:")]:
        del sys.modules[key]


def run_m4bt(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    """``python -m m4bt ARGS`` in ``cwd``; only the worktree on the path (plugins are found beside trees)."""
    env = {**os.environ, "PYTHONPATH": str(WORKTREE)}
    return subprocess.run(
        [sys.executable, "-m", "m4bt", *args], capture_output=True, text=True, env=env, cwd=cwd, timeout=120
    )


def test_validate_reports_every_bad_file_without_a_traceback(files: Path) -> None:
    names = sorted(BAD_FILES)
    result = run_m4bt("validate", "good.yaml", *names, cwd=files)
    assert result.returncode == 2
    assert "Traceback" not in result.stderr + result.stdout
    assert "good.yaml: ok" in result.stdout
    lines = result.stderr.splitlines()
    for name in names:
        assert any(line.startswith(f"{name}:") for line in lines), f"no error for {name}:\n{result.stderr}"
    assert lines[-1] == f"{len(lines) - 1} error(s) in {len(names)} of {len(names) + 1} file(s)"
    assert "syntax.yaml:3:1: YAML syntax error" in result.stderr
    assert "tabs.yaml:2:1: tab character in indentation" in result.stderr
    assert "duplicate.yaml:2:1: duplicate key 'root' (first at line 1)" in result.stderr
    assert "unknown_param.yaml:4:12: /CliProduce: unknown parameter 'rate'" in result.stderr
    assert "missing_plugin.yaml:1:11: plugin module 'm4bt_no_such_module' not found" in result.stderr
    assert "mission.yaml:1:1: " in result.stderr


def test_validate_exit_status(
    files: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.chdir(files)
    assert validate_main(["good.yaml"]) == 0
    assert validate_main(["empty.yaml"]) == 2
    captured = capsys.readouterr()
    assert "empty.yaml:1:1: empty tree file" in captured.err
    with pytest.raises(SystemExit) as usage:
        validate_main([])
    assert usage.value.code == 2


def test_validate_delegates_mission_files(files: Path, capsys: pytest.CaptureFixture[str]) -> None:
    status = validate_main([str(files / "mission.yaml")])
    err = capsys.readouterr().err
    assert status == 2
    try:
        import m4bt.executive.mission as executive
    except ImportError:
        executive = None
    if executive is None or not hasattr(executive, "validate_mission"):
        assert "mission validation is unavailable" in err
    else:
        assert "mission validation is unavailable" not in err


@pytest.mark.parametrize("output_format", ["ascii", "unicode", "dot"])
def test_show_text_and_dot(
    files: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], output_format: str
) -> None:
    assert show_main([str(files / "good.yaml"), "--format", output_format]) == 0
    out = capsys.readouterr().out
    if output_format == "unicode":
        assert out == (
            "Main  [sequence, memory]\n"
            "├── Limit  [rate_limiter 2 Hz]\n"
            "│   └── CliProduce\n"
            '└── Use "it"  [CliConsume]\n'
        )
    elif output_format == "ascii":
        assert out.splitlines()[1] == "+-- Limit  [rate_limiter 2 Hz]"
    else:
        assert out.startswith('digraph "Main" {')
        assert 'label="Use \\"it\\"\\nCliConsume"' in out
        assert out.count("->") == 3


@pytest.mark.skipif(shutil.which("dot") is None, reason="Graphviz is not installed")
@pytest.mark.parametrize(("output_format", "magic"), [("svg", b"<?xml"), ("png", b"\x89PNG")])
def test_show_svg_and_png(
    files: Path, monkeypatch: pytest.MonkeyPatch, output_format: str, magic: bytes
) -> None:
    output = files / f"tree.{output_format}"
    assert show_main([str(files / "good.yaml"), "--format", output_format, "--output", str(output)]) == 0
    assert output.read_bytes().startswith(magic)


def test_show_a_bad_file_prints_errors(files: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert show_main([str(files / "no_children.yaml")]) == 2
    assert "a sequence needs at least one child" in capsys.readouterr().err


def test_schema_is_valid_2020_12_and_accepts_a_good_tree(files: Path) -> None:
    schema = tree_schema(REGISTRY)
    validator_class = jsonschema.validators.validator_for(schema)
    assert validator_class is jsonschema.Draft202012Validator
    validator_class.check_schema(schema)
    validator = validator_class(schema)
    good = yaml.safe_load(
        """
        parameters: {n: 2}
        root:
          sequence: Main
          memory: true
          children:
            - retry: R
              attempts: ${n}
              child: {behaviour: Consume, params: {gain: 2, mode: slow}, ports: {inp: "{x}"}}
            - behaviour: Produce
              ports: {out: "{x}"}
            - parallel: P
              policy: success_on_selected
              selected: [A]
              children: [{behaviour: Scripted, name: A}]
            - guard: G
              condition: {behaviour: Scripted}
              child: {subtree: S, params: {k: 1}, ports: {a: "{x}"}}
        subtrees:
          S: {file: s.yaml}
        """
    )
    assert list(validator.iter_errors(good)) == []


@pytest.mark.parametrize(
    "bad",
    [
        {"root": {"behaviour": "Consume", "params": {"gain": "fast"}}},
        {"root": {"behaviour": "Consume", "params": {"mode": "medium"}}},
        {"root": {"behaviour": "NeedsCount"}},
        {"root": {"behaviour": "Nope"}},
        {"root": {"sequence": "S", "children": [{"behaviour": "Scripted"}]}},
        {"root": {"inverter": "I", "children": [{"behaviour": "Scripted"}]}},
        {"root": {"timeout": "T", "seconds": 0, "child": {"behaviour": "Scripted"}}},
        {"roots": {}},
    ],
)
def test_schema_rejects_bad_trees(bad: dict[str, object]) -> None:
    validator = jsonschema.Draft202012Validator(tree_schema(REGISTRY))
    assert list(validator.iter_errors(bad)), bad


def test_schema_describes_parameters_with_units_defaults_and_required() -> None:
    definitions = tree_schema(REGISTRY)["$defs"]
    consume = definitions["behaviour.Consume"]["properties"]["params"]
    assert consume["properties"]["gain"]["description"] == "a length [m]"
    assert consume["properties"]["gain"]["default"] == 1.0
    assert consume["properties"]["mode"]["anyOf"][0] == {"type": "string", "enum": ["fast", "slow"]}
    assert definitions["behaviour.NeedsCount"]["properties"]["params"]["required"] == ["count"]
    node = tree_schema(Registry())["$defs"]["node"]
    assert node["oneOf"][-1] == {"required": ["subtree"]}
    assert node["allOf"][-1]["then"] == {
        "properties": {"behaviour": {"type": "string", "description": BEHAVIOUR_DOC}}
    }


def test_test_plugins_stay_out_of_the_default_registry() -> None:
    assert "CliProduce" not in DEFAULT_REGISTRY


def test_schema_accepts_the_project_trees() -> None:
    importlib.import_module("m4bt.behaviours")
    validator = jsonschema.Draft202012Validator(tree_schema(DEFAULT_REGISTRY))
    for path in sorted((WORKTREE / "trees").glob("*.yaml")):
        errors = [error.message for error in validator.iter_errors(yaml.safe_load(path.read_text()))]
        assert errors == [], path


def test_schema_command_writes_json(tmp_path: Path) -> None:
    output = tmp_path / "tree.schema.json"
    assert schema_main(["--output", str(output)]) == 0
    schema = json.loads(output.read_text())
    assert schema["$schema"] == "https://json-schema.org/draft/2020-12/schema"
    assert {"sequence", "rate_limiter", "guard", "subtree_instance"} <= set(schema["$defs"])
