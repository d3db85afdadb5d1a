"""What the command line says to a newcomer: folders, typos, tree files, where files were written."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from m4bt.learning.training import cli_main as train_main
from m4bt.run import cli_main
from m4bt.tree.commands import schema_main, show_main

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def project(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A copy of the shipped missions and trees, as the working directory."""
    shutil.copytree(ROOT / "missions", tmp_path / "missions")
    shutil.copytree(ROOT / "trees", tmp_path / "trees")
    monkeypatch.chdir(tmp_path)
    return tmp_path


def test_run_of_a_folder_says_it_is_a_folder(project: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli_main(["missions/"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(
        "m4bt run: missions is a folder; name a mission file in it: missions/blocked_goal.yaml"
    )


def test_a_mistyped_mission_gets_a_did_you_mean(project: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli_main(["missions/defualt.yaml"]) == 2
    assert "mission file missions/defualt.yaml not found; did you mean missions/default.yaml" in (
        capsys.readouterr().err
    )


def test_run_of_a_tree_file_says_how_to_run_one(project: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli_main(["trees/default.yaml"]) == 2
    err = capsys.readouterr().err
    assert "trees/default.yaml is a tree file, not a mission" in err
    assert "'m4bt run missions/default.yaml'" in err and "'m4bt show trees/default.yaml'" in err


@pytest.mark.skipif(shutil.which("dot") is None, reason="Graphviz is not installed")
def test_show_png_without_output_writes_tree_png_and_says_so(
    project: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert show_main(["trees/default.yaml", "--format", "png"]) == 0
    assert (project / "default.png").read_bytes().startswith(b"\x89PNG")
    assert capsys.readouterr().err == "wrote default.png\n"


def test_schema_says_where_it_wrote(project: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert schema_main(["--output", "tree.schema.json"]) == 0
    assert capsys.readouterr().err.startswith("wrote tree.schema.json")
    assert (project / "tree.schema.json").stat().st_size > 0


def test_train_help_says_the_weights_go_to_a_run_folder(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        train_main(["--help"])
    help_text = " ".join(capsys.readouterr().out.split())
    assert "runs/train-traversability-NNN/" in help_text and "unless --output is given" in help_text


def test_validating_a_mission_loads_no_compiled_kernel_search_or_network() -> None:
    """``m4bt validate`` stays quick (every shipped mission in under 2 s on the 2-core machine)
    by not loading what only a run needs: numba (its import alone is 0.3 s), the A* search,
    the footprint check and torch. A module that validation imports and that pulls one of them
    in again fails here."""
    code = (
        "import sys\n"
        "from m4bt import cli\n"
        "status = cli.main(['validate', 'missions/default.yaml'])\n"
        "heavy = ('numba', 'torch', 'm4bt.planning.astar', 'm4bt.planning.footprint')\n"
        "print(status, sorted(m for m in heavy if m in sys.modules))\n"
    )
    completed = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert completed.returncode == 0, completed.stderr
    assert completed.stdout.strip().splitlines()[-1] == "0 []"
