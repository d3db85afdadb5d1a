"""The thesis's offline table, reproduced on the two scenario files, and the scenario format."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from benchmarks.planning import DATA_DIR, SCENARIO_FILES
from m4bt.config import EnergyConfig, PlannerConfig
from m4bt.planning.scenario import ScenarioError, compare_planners, load_scenario


@pytest.mark.parametrize("name", SCENARIO_FILES)
def test_thesis_table_ours_is_5_to_15_pct_longer_and_cuts_terrain_cost_by_95_pct(name: str) -> None:
    scenario = load_scenario(DATA_DIR / name)
    assert scenario.terrain_weight == 8.0
    comparison = compare_planners(scenario, PlannerConfig(), EnergyConfig())
    assert comparison.occupancy.found and comparison.aware.found
    assert 5.0 <= comparison.distance_increase_pct <= 15.0
    assert comparison.terrain_cost_reduction_pct >= 95.0
    # The occupancy-only path crosses the cloth about as far as the thesis's did.
    assert comparison.occupancy.terrain_cost == pytest.approx(
        scenario.thesis["occupancy_terrain_cost"], rel=0.2
    )
    assert comparison.occupancy.length_m == pytest.approx(scenario.thesis["occupancy_length_m"], rel=0.05)


def test_start_goal_distances_are_those_of_the_thesis() -> None:
    distances = [
        float(np.hypot(*np.subtract(s.goal_xy, s.start_xy)))
        for s in (load_scenario(DATA_DIR / name) for name in SCENARIO_FILES)
    ]
    assert distances == pytest.approx([5.0, 7.5])


def test_shapes_paint_the_highest_cost(tmp_path: Path) -> None:
    path = tmp_path / "s.yaml"
    path.write_text(
        """
resolution_m: 0.5
size_m: [3.0, 2.0]
origin_xy: [0.0, 0.0]
start_xy: [0.25, 0.25]
goal_xy: [2.75, 0.25]
terrain_weight: 8
shapes:
  - {kind: rectangle, min_xy: [0.9, 0.0], max_xy: [2.1, 2.0], cost: 40}
  - {kind: disc, centre_xy: [1.75, 1.25], radius_m: 0.3, cost: 100, edge_m: 0.5, edge_cost: 20}
"""
    )
    scenario = load_scenario(path)
    expected = np.array(
        [
            [0, 0, 40, 40, 0, 0],
            [0, 0, 40, 40, 20, 0],
            [0, 0, 40, 100, 20, 0],
            [0, 0, 40, 40, 20, 0],
        ],
        dtype=np.int8,
    )
    np.testing.assert_array_equal(scenario.grid.data, expected)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[1, 2]", "must be a mapping"),
        ("resolution_m: 0.1\nsize_m: [1, 1]\norigin_xy: [0, 0]\nshapes: []\ngoal_xy: [0, 0]", "'start_xy'"),
        ("resolution_m: 0.1\nsize_m: [1, 1]\norigin_xy: [0, 0]\nshapes: [{kind: blob, cost: 1}]", "kind"),
        (
            "resolution_m: 0.1\nsize_m: [1, 1]\norigin_xy: [0, 0]\n"
            "shapes: [{kind: disc, centre_xy: [0, 0], radius_m: 1, cost: 300}]",
            "cost in 0..100",
        ),
        (
            "resolution_m: 0.1\nsize_m: [1, 1]\norigin_xy: [0, 0]\n"
            "shapes: [{kind: rectangle, min_xy: [0, 0], max_xy: [1, 1], cost: 5, colour: red}]",
            "unknown key 'colour'",
        ),
        ("resolution_m: -1\nsize_m: [1, 1]\norigin_xy: [0, 0]\nshapes: []", "positive"),
        ("a: [unclosed", "YAML syntax error"),
        (
            "resolution_m: 0.0001\nsize_m: [1000, 1000]\norigin_xy: [0, 0]\nshapes: []",
            "at most 16000000 cells",
        ),
        (
            "a: &a [1, 1, 1, 1, 1, 1, 1, 1, 1, 1]\nb: &b [*a, *a, *a, *a, *a, *a, *a, *a, *a, *a]\n"
            "c: &c [*b, *b, *b, *b, *b, *b, *b, *b, *b, *b]\nd: [*c, *c, *c, *c, *c, *c, *c, *c, *c, *c]",
            "aliases",
        ),
    ],
)
def test_bad_scenario_file_names_the_problem(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ScenarioError, match=message):
        load_scenario(path)
