"""The missions bench's comparison with the baseline: all completed worlds, and those driven by both."""

from __future__ import annotations

import pytest

from benchmarks.missions import comparison


def run(
    world: str,
    distance_m: float,
    terrain_cost: float,
    flights: int = 0,
    outcome: str = "SUCCEEDED",
    oracle_m: float | None = None,
    terrain_cost_network_t: float | None = None,
) -> dict:
    return {
        "world": world,
        "outcome": outcome,
        "distance_m": distance_m,
        "terrain_cost": terrain_cost,
        "terrain_cost_network_t": terrain_cost if terrain_cost_network_t is None else terrain_cost_network_t,
        "flights": flights,
        "oracle": {"ground_m": oracle_m},
    }


def test_the_ground_figures_leave_out_the_worlds_where_either_flew() -> None:
    ours = [
        run("a", 11.0, 1.0),
        run("b", 14.0, 0.0),
        run("c", 9.0, 2.0),
        run("d", 5.0, 0.0, outcome="FAILED"),
    ]
    base = [
        run("a", 10.0, 20.0),
        run("b", 7.0, 0.0, flights=1),
        run("c", 9.0, 18.0, flights=0),
        run("d", 5.0, 1.0),
    ]
    figures = comparison(ours, base)
    assert figures["compared_worlds"] == 3  # d failed for us
    assert figures["distance_increase_pct"] == pytest.approx(100.0 * (34.0 / 26.0 - 1.0), abs=0.01)
    assert figures["ground_compared_worlds"] == 2  # b: the baseline flew a straight hop
    assert figures["ground_distance_increase_pct"] == pytest.approx(100.0 * (20.0 / 19.0 - 1.0), abs=0.01)
    assert figures["ground_terrain_cost_reduction_pct"] == pytest.approx(100.0 * (1.0 - 3.0 / 38.0), abs=0.01)


def test_the_network_t_yardstick_is_reported_beside_the_reference() -> None:
    ours = [run("a", 10.0, 1.0, terrain_cost_network_t=4.0), run("b", 10.0, 0.0, terrain_cost_network_t=2.0)]
    base = [
        run("a", 9.0, 10.0, terrain_cost_network_t=30.0),
        run("b", 9.0, 10.0, terrain_cost_network_t=10.0),
    ]
    figures = comparison(ours, base)
    assert figures["terrain_cost_reduction_pct"] == pytest.approx(95.0)
    assert figures["terrain_cost_network_t"] == 6.0 and figures["baseline_terrain_cost_network_t"] == 40.0
    assert figures["terrain_cost_reduction_network_t_pct"] == pytest.approx(85.0)


def test_the_oracle_distance_figures_use_the_driven_worlds_where_the_oracle_has_a_route() -> None:
    ours = [
        run("a", 12.0, 0.0, oracle_m=10.0),
        run("b", 14.0, 0.0, oracle_m=9.0),  # the baseline flew: left out
        run("c", 9.0, 0.0),  # no oracle route: left out
        run("d", 11.0, 0.0, oracle_m=9.5),
    ]
    base = [run("a", 9.0, 5.0), run("b", 8.0, 0.0, flights=1), run("c", 8.0, 3.0), run("d", 8.0, 4.0)]
    figures = comparison(ours, base)
    assert figures["oracle_compared_worlds"] == 2
    assert figures["oracle_distance_m"] == pytest.approx(19.5)
    assert figures["oracle_distance_increase_pct"] == pytest.approx(100.0 * (19.5 / 17.0 - 1.0), abs=0.01)
    assert figures["distance_vs_oracle_pct"] == pytest.approx(100.0 * (23.0 / 19.5 - 1.0), abs=0.01)
