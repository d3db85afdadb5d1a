"""Exit statuses: 0 success, 1 the mission failed, 2 bad input (never a traceback), 3 internal error."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from m4bt import cli
from m4bt.config import M4Config
from m4bt.hardware.drive import cli_main as drive_main
from m4bt.perception.traversability import (
    TraversabilityNet,
    WeightsError,
    load_weights,
    save_weights,
)
from m4bt.run import cli_main

ROOT = Path(__file__).resolve().parents[1]
TREE = ROOT / "trees" / "default.yaml"


def mission(tmp_path: Path, config: str) -> Path:
    path = tmp_path / "m.yaml"
    path.write_text(
        f"tree: {TREE}\nworld: {{preset: highbay}}\ngoals: [[9, 5]]\ntime_limit_s: 3\nconfig:\n  {config}\n"
    )
    return path


@pytest.mark.parametrize(
    ("config", "message"),
    [
        (
            "executive: {tick_rate_hz: 0}",
            "m.yaml:6:29: config: 'executive.tick_rate_hz': expected a number > 0 and <= 1000 (Hz)",
        ),
        (
            "controller: {max_speed_mps: .inf}",
            "m.yaml:6:31: config: 'controller.max_speed_mps': expected a number > 0 (m/s), found inf",
        ),
        (
            "planner: {replan_rate_hz: -1}",
            "m.yaml:6:29: config: 'planner.replan_rate_hz': expected a number > 0 and <= 1000 (Hz)",
        ),
        ("executive: {mission_timeout_s: -5}", "'executive.mission_timeout_s': expected a number > 0 (s)"),
    ],
)
def test_a_config_value_out_of_range_is_bad_input(
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
    config: str,
    message: str,
) -> None:
    monkeypatch.chdir(tmp_path)
    assert cli_main([str(mission(tmp_path, config)), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


def test_a_corrupt_weights_file_is_bad_input_without_torchs_advice(tmp_path: Path) -> None:
    weights = tmp_path / "bad.pt"
    weights.write_bytes(bytes(range(256)) * 4)
    path = mission(tmp_path, f"traversability: {{weights_path: {weights}}}")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    result = subprocess.run(
        [sys.executable, "-m", "m4bt", "run", str(path), "--quiet"],
        capture_output=True,
        text=True,
        env=env,
        cwd=tmp_path,
        timeout=240,
    )
    assert result.returncode == 2, result.stderr
    assert "Traceback" not in result.stderr
    assert f"cannot read traversability weights {weights}: a damaged file" in result.stderr
    assert "weights_only` set to `False" not in result.stderr  # never advise running the file's code


def saved_payload(tmp_path: Path) -> tuple[TraversabilityNet, Path, dict[str, object]]:
    config = M4Config().traversability
    net = TraversabilityNet(config)
    path = tmp_path / "w.pt"
    save_weights(net, config, path, {"note": "test"})
    return net, path, torch.load(path, weights_only=True)


@pytest.mark.parametrize(
    ("damage", "message"),
    [
        ("state_dict_list", "has no state_dict of named tensors"),
        ("state_dict_missing", "has no state_dict of named tensors"),
        ("tensor_is_a_string", "has no state_dict of named tensors"),
        ("all_nan", "holds NaN or infinite weights"),
        ("one_inf", "holds NaN or infinite weights"),
        ("info_list", "'info' that is not a mapping"),
    ],
)
def test_malformed_or_non_finite_weights_raise_weights_error(
    tmp_path: Path, damage: str, message: str
) -> None:
    net, path, payload = saved_payload(tmp_path)
    state = payload["state_dict"]
    assert isinstance(state, dict)
    if damage == "state_dict_list":
        payload["state_dict"] = list(state.values())
    elif damage == "state_dict_missing":
        del payload["state_dict"]
    elif damage == "tensor_is_a_string":
        state[next(iter(state))] = "weights"
    elif damage == "all_nan":
        payload["state_dict"] = {name: torch.full_like(tensor, math.nan) for name, tensor in state.items()}
    elif damage == "one_inf":
        name = next(iter(state))
        state[name] = state[name].clone().fill_(math.inf)
    else:
        payload["info"] = [1, 2]
    torch.save(payload, path)
    with pytest.raises(WeightsError, match=message):
        load_weights(net, M4Config().traversability, path)


def test_good_weights_still_load(tmp_path: Path) -> None:
    net, path, _ = saved_payload(tmp_path)
    assert load_weights(net, M4Config().traversability, path) == {"note": "test"}


def fails_with_a_bug(argv: list[str]) -> int:
    raise RuntimeError("a bug")


def fails_with_bad_input(argv: list[str]) -> int:
    raise WeightsError("weights are bad")


def test_an_internal_error_exits_3_and_bad_input_2(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setitem(cli.COMMANDS, "bug", ("tests.test_exit_codes", "fails_with_a_bug", ""))
    monkeypatch.setitem(cli.COMMANDS, "bad", ("tests.test_exit_codes", "fails_with_bad_input", ""))
    assert cli.main(["bug"]) == 3
    err = capsys.readouterr().err
    assert "RuntimeError: a bug" in err and "m4bt bug: internal error" in err
    assert cli.main(["bad"]) == 2
    err = capsys.readouterr().err
    assert err == "m4bt bad: weights are bad\n"


@pytest.mark.parametrize("period", ["0", "-1", "nan"])
def test_drive_refuses_a_status_period_that_is_not_positive(
    period: str, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as raised:
        drive_main(["--port", "/dev/null", "--status-period", period])
    assert raised.value.code == 2
    assert "--status-period must be a positive number of seconds" in capsys.readouterr().err
