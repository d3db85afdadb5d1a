"""Worlds: the YAML format, features, presets, seeded generation, masks, and bad input."""

from __future__ import annotations

import math
import textwrap
from pathlib import Path

import numpy as np
import pytest

from m4bt.config import M4Config
from m4bt.sim.terrain import Box, Material
from m4bt.sim.world import (
    FEATURE_TYPES,
    PRESETS,
    Wall,
    WorldError,
    WorldSpec,
    build_world,
    load_world,
    world_from_yaml,
)
from m4bt.tree.yaml_source import parse_yaml
from m4bt.types import Pose2D


def write(tmp_path: Path, text: str, name: str = "mission.yaml") -> Path:
    path = tmp_path / name
    path.write_text(textwrap.dedent(text).lstrip("\n"))
    return path


def line_of(path: Path, needle: str) -> int:
    """1-based number of the first line of ``path`` containing ``needle``."""
    for number, line in enumerate(path.read_text().splitlines(), start=1):
        if needle in line:
            return number
    raise AssertionError(f"{needle!r} not in {path}")


@pytest.fixture(scope="module")
def highbay():
    return build_world(PRESETS["highbay"]())


def test_highbay_is_15_by_10_with_a_cloth_across_the_short_route(highbay) -> None:
    x_min, x_max, y_min, y_max = highbay.extent_m
    assert (x_max - x_min, y_max - y_min) == pytest.approx((15.0, 10.0))
    assert highbay.start == Pose2D(1.5, 5.0, 0.0)
    assert highbay.is_free(1.5, 5.0)
    # The straight line along y = 5 crosses cloth, and the cloth ends leave floor on both sides.
    xs = np.linspace(1.5, 13.5, 600)
    on_route = highbay.terrain.material_at(xs, np.full_like(xs, 5.0))
    assert (on_route == Material.CLOTH).sum() * (xs[1] - xs[0]) == pytest.approx(1.2, abs=0.05)
    assert highbay.terrain.material_at(7.0, 2.5) == Material.FLOOR
    assert highbay.terrain.material_at(7.0, 7.5) == Material.FLOOR
    # Tables, boxes and the ramp's sides are obstacles; the ramp itself is climbable floor.
    assert highbay.is_impassable(3.0 - 0.75, 9.2) and not highbay.is_free(3.0, 9.2)
    assert highbay.terrain.height_at(10.6, 6.45) == pytest.approx(0.15, abs=0.02)
    assert not highbay.is_impassable(10.6, 6.3)
    assert highbay.is_impassable(11.2, 7.2)  # ramp side at its full 0.3 m height


def test_highbay_narrow_passage_fits_the_robot(highbay) -> None:
    """Region 1: between the ramp (x <= 11.2) and the box stack (x >= 12.3) the footprint fits."""
    width = highbay.footprint.width_m
    xs = np.linspace(11.2, 12.3, 111)
    passable = ~np.array([highbay.is_impassable(x, 6.6) for x in xs])
    assert passable.sum() * (xs[1] - xs[0]) > width + 0.2


def test_features_by_coordinates_from_yaml(tmp_path: Path) -> None:
    path = write(
        tmp_path,
        """
        name: demo
        world:
          size_m: [6.0, 4.0]
          resolution_m: 0.05
          origin_m: [-1.0, -2.0]
          start: {x: 0.0, y: 0.0, yaw_rad: 0.5}
          features:
            - {type: box, x: 2.0, y: 1.0, length_m: 0.5, width_m: 0.5, height_m: 0.4}
            - {type: wall, x0: -1.0, y0: -1.9, x1: 5.0, y1: -1.9, height_m: 0.8}
            - {type: cloth, x: 2.0, y: -1.0, length_m: 1.0, width_m: 0.8, seed: 3}
            - {type: gap, x: 4.0, y: 0.0, length_m: 0.6, width_m: 0.6, depth_m: 0.3}
            - {type: table, x: 4.0, y: 1.4, length_m: 1.0, width_m: 0.5}
        """,
    )
    world = load_world(path)
    assert world.start == Pose2D(0.0, 0.0, 0.5)
    assert world.extent_m == pytest.approx((-1.0, 5.0, -2.0, 2.0))
    assert world.terrain.height_at(2.0, 1.0) == pytest.approx(0.4)
    assert world.terrain.height_at(2.0, -1.9) == pytest.approx(0.8)
    assert world.terrain.material_at(2.0, -1.0) == Material.CLOTH
    assert world.terrain.height_at(4.0, 0.0) == pytest.approx(-0.3)
    assert world.terrain.height_at(4.0, 1.4) == pytest.approx(0.75)
    assert world.terrain.material_at(0.0, 0.0) == Material.FLOOR
    assert world.is_impassable(2.0 - 0.25, 1.0) and world.is_impassable(4.0 - 0.3, 0.0)
    assert not world.is_free(4.0, 0.0)  # in the gap


def test_every_feature_type_can_be_written_in_a_world_file(tmp_path: Path) -> None:
    entries = {
        "floor_noise": "{type: floor_noise, amplitude_m: 0.004}",
        "box": "{type: box, x: 1, y: 1, length_m: 0.4, width_m: 0.4, height_m: 0.3}",
        "steps": "{type: steps, x: 3, y: 1, yaw_rad: 0, width_m: 1, rise_m: 0.1, run_m: 0.3, count: 2}",
        "ramp": "{type: ramp, x: 5, y: 1, yaw_rad: 0, length_m: 1, width_m: 1, rise_m: 0.2}",
        "plank": "{type: plank, x: 1, y: 3, yaw_rad: 0.3, length_m: 1, width_m: 0.2, thickness_m: 0.04}",
        "rubble": "{type: rubble, x: 3, y: 3, radius_m: 0.4, stone_size_m: 0.1, count: 30, seed: 2}",
        "cloth": "{type: cloth, x: 5, y: 3, length_m: 0.8, width_m: 0.8}",
        "gap": "{type: gap, x: 1, y: 5, length_m: 1, width_m: 0.3, depth_m: 0.2}",
        "wall": "{type: wall, x0: 3, y0: 5, x1: 5, y1: 5.5}",
        "table": "{type: table, x: 6.5, y: 5}",
    }
    assert set(entries) == set(FEATURE_TYPES)
    body = "\n".join(f"    - {entry}" for entry in entries.values())
    path = write(tmp_path, f"world:\n  size_m: [8, 7]\n  features:\n{body}\n")
    world = load_world(path)
    assert [type(feature).kind for feature in world.features] == list(entries)
    disc = np.linspace(2.6, 3.4, 41)
    assert (world.terrain.material_at(*np.meshgrid(disc, disc)) == Material.RUBBLE).mean() > 0.1
    assert world.terrain.height_at(3.0 + 0.45, 1.0) == pytest.approx(0.2)  # second step
    assert world.terrain.height_at(5.9, 1.0) == pytest.approx(0.2, abs=0.02)  # top of the ramp


def test_a_world_only_file_and_a_preset_with_added_features(tmp_path: Path) -> None:
    path = write(
        tmp_path,
        """
        preset: highbay
        start: {x: 2.0, y: 2.0}
        features:
          - {type: box, x: 7.0, y: 8.5, length_m: 0.5, width_m: 0.5, height_m: 0.5}
        """,
    )
    world = load_world(path)
    assert world.name == "highbay"
    assert world.start == Pose2D(2.0, 2.0, 0.0)
    assert world.terrain.height_at(7.0, 8.5) == pytest.approx(0.5)
    assert len(world.features) == len(PRESETS["highbay"]().features) + 1


def test_start_defaults_to_the_free_cell_nearest_the_centre() -> None:
    world = build_world(
        WorldSpec(size_m=(4.0, 4.0), features=(Box(0.0, 0.0, 1.0, 1.0, 0.5),), origin_m=(-2.0, -2.0))
    )
    assert world.is_free(world.start.x, world.start.y)
    distance = math.hypot(world.start.x, world.start.y)
    # Box half-side 0.5 (its face cells and the floor cells beside them are impassable) and the
    # footprint's circumradius.
    expected = 0.5 + world.footprint.circumradius_m
    assert expected - 0.05 < distance < expected + 0.1


def test_generated_worlds_are_deterministic_in_the_seed(tmp_path: Path) -> None:
    text = """
    world:
      size_m: [10, 8]
      start: {x: 1.0, y: 4.0}
      generate:
        seed: {seed}
        boxes: 8
        cloths: 2
        rubble: 1
        ramps: 1
        walls: 2
        keep_clear: [[1.0, 4.0], [9.0, 4.0]]
    """
    first = load_world(write(tmp_path, text.replace("{seed}", "7"), "a.yaml"))
    again = load_world(write(tmp_path, text.replace("{seed}", "7"), "b.yaml"))
    other = load_world(write(tmp_path, text.replace("{seed}", "8"), "c.yaml"))
    assert np.array_equal(first.terrain.height_m, again.terrain.height_m)
    assert np.array_equal(first.terrain.material, again.terrain.material)
    assert not np.array_equal(first.terrain.height_m, other.terrain.height_m)
    kinds = [type(feature).kind for feature in first.features]
    assert kinds.count("box") >= 6 and kinds.count("wall") == 2 and "cloth" in kinds
    for world in (first, other):
        assert world.is_free(1.0, 4.0) and world.is_free(9.0, 4.0)
        assert world.impassable.any()


def test_goal_outside_the_world_is_detectable(highbay) -> None:
    assert highbay.contains(14.9, 9.9)
    assert not highbay.contains(15.0, 5.0)
    assert not highbay.contains(-0.01, 5.0)
    assert not highbay.contains(7.0, 10.5)
    assert highbay.is_impassable(20.0, 5.0)


def test_first_free_point_past_a_blockage() -> None:
    world = build_world(
        WorldSpec(size_m=(10.0, 4.0), features=(Wall(5.0, 0.5, 5.0, 3.5),), start=Pose2D(1.0, 2.0, 0.0))
    )
    landing = world.first_free_along(1.0, 2.0, 9.0, 2.0)
    assert landing is not None
    x, y = landing
    assert y == pytest.approx(2.0)
    assert world.is_free(x, y)
    # Just past the wall: half its thickness (its face cells are impassable) and the footprint's
    # circumradius.
    expected = 5.0 + 0.05 + world.footprint.circumradius_m
    assert expected - 0.05 < x < expected + 0.1
    assert world.first_free_along(1.0, 2.0, 3.0, 2.0) == (3.0, 2.0)


# ----------------------------------------------------------------------------- bad input


def test_unknown_feature_type_names_file_line_and_column(tmp_path: Path) -> None:
    path = write(
        tmp_path,
        """
        world:
          size_m: [5, 5]
          features:
            - {type: box, x: 1, y: 1, length_m: 0.5, width_m: 0.5, height_m: 0.3}
            - type: trampoline
              x: 2.0
        """,
    )
    with pytest.raises(WorldError) as caught:
        load_world(path)
    line = line_of(path, "trampoline")
    column = path.read_text().splitlines()[line - 1].index("trampoline") + 1
    assert str(caught.value).startswith(f"{path}:{line}:{column}: unknown feature type 'trampoline'")
    assert "box" in str(caught.value) and "cloth" in str(caught.value)
    assert caught.value.where.line == line


@pytest.mark.parametrize(
    ("entry", "needle", "message"),
    [
        (
            "{type: box, x: 1, y: 1, length_m: 0.5, width_m: 0.5, height_m: tall}",
            "tall",
            "box.height_m must be",
        ),
        (
            "{type: box, x: 1, y: 1, length_m: 0.5, width_m: 0.5, height_m: 0.3, colour: 2}",
            "colour",
            "no field 'colour'",
        ),
        ("{type: box, x: 1, y: 1}", "type: box", "needs length_m, width_m, height_m"),
        (
            "{type: rubble, x: 1, y: 1, radius_m: 0.5, stone_size_m: 0.1, count: 2.5}",
            "2.5",
            "must be an integer",
        ),
        ("{x: 1, y: 1}", "x: 1", "needs a 'type'"),
    ],
)
def test_bad_feature_fields_point_at_their_line(
    tmp_path: Path, entry: str, needle: str, message: str
) -> None:
    path = write(
        tmp_path, f"world:\n  size_m: [5, 5]\n  features:\n    - {{type: floor_noise}}\n    - {entry}\n"
    )
    with pytest.raises(WorldError, match=message) as caught:
        load_world(path)
    assert caught.value.where.line == line_of(path, needle) == 5


def test_no_free_start_cell_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(WorldError, match="no free start cell") as caught:
        load_world(write(tmp_path, "world:\n  size_m: [0.6, 0.6]\n", "tiny.yaml"))
    assert "footprint" in str(caught.value)
    # A world that is all trench has no free cell either.
    path = write(
        tmp_path,
        "world:\n  size_m: [4, 4]\n  features:\n"
        "    - {type: gap, x: 2, y: 2, length_m: 4, width_m: 4, depth_m: 0.5}\n",
        "trench.yaml",
    )
    with pytest.raises(WorldError, match="no free start cell"):
        load_world(path)


def test_a_start_on_an_obstacle_names_the_start_line_and_the_nearest_free_cell(tmp_path: Path) -> None:
    path = write(
        tmp_path,
        """
        world:
          size_m: [6, 6]
          features:
            - {type: box, x: 3, y: 3, length_m: 1, width_m: 1, height_m: 0.5}
          start: {x: 3.0, y: 3.2}
        """,
    )
    with pytest.raises(
        WorldError, match=r"no free start cell at \(3.00, 3.20\).*nearest free cell is at"
    ) as caught:
        load_world(path)
    assert caught.value.where.line == line_of(path, "start:")


@pytest.mark.parametrize(
    ("text", "needle", "message"),
    [
        ("world:\n  size_m: [5, 5]\n  colour: red\n", "colour", "'world' has no key 'colour'"),
        ("world:\n  size_m: [5]\n", "size_m", "size_m must be a list of two numbers"),
        ("world:\n  size_m: [5, -5]\n", "size_m", "size_m must be positive"),
        ("world:\n  size_m: [5, 5]\n  resolution_m: 0\n", "resolution_m", "resolution_m must be positive"),
        ("world:\n  preset: moon\n", "moon", "unknown world preset 'moon'"),
        ("world:\n  resolution_m: 0.05\n", "world:", "needs 'size_m'"),
        ("world:\n  size_m: [5, 5]\n  generate: {seed: 1, castles: 3}\n", "castles", "no key 'castles'"),
        ("world:\n  size_m: [5, 5]\n  generate: {boxes: -1}\n", "boxes", "whole number >= 0"),
        ("world:\n  size_m: [5, 5]\n  generate: {box_size_m: [0.9, 0.2]}\n", "box_size_m", "low <= high"),
        ("world:\n  size_m: [5, 5]\n  start: {x: 1}\n", "start", "'start' needs 'y'"),
        ("world:\n  size_m: [5, 5]\n  features: {type: box}\n", "features", "'features' must be a list"),
        (
            "world:\n  size_m: [5, 5]\n  size_m: [6, 6]\n",
            "size_m: [6",
            "duplicate key 'size_m' \\(first at line 2\\)",
        ),
        ("world:\n  size_m: [5, 5\n", "size_m", "YAML syntax error"),
    ],
)
def test_bad_world_files_give_file_line_errors(tmp_path: Path, text: str, needle: str, message: str) -> None:
    path = write(tmp_path, text)
    with pytest.raises(WorldError, match=message) as caught:
        load_world(path)
    assert str(caught.value).startswith(f"{path}:")
    assert caught.value.where.line in (line_of(path, needle), line_of(path, needle) + 1)


def test_unsafe_yaml_tags_are_refused(tmp_path: Path) -> None:
    path = write(tmp_path, "world: !!python/object/apply:os.system ['true']\n")
    with pytest.raises(WorldError, match="YAML error"):
        load_world(path)


def test_a_missing_file_is_a_world_error(tmp_path: Path) -> None:
    with pytest.raises(WorldError, match="world file not found"):
        load_world(tmp_path / "absent.yaml")


def test_every_problem_of_a_world_is_reported_at_once(tmp_path: Path) -> None:
    path = write(
        tmp_path,
        """
        world:
          size_m: [5, 5]
          colour: red
          features:
            - {type: boxes, x: 1, y: 1}
            - {type: box, x: 1, y: 1, length_m: 0.5, width_m: 0.5, hieght_m: 0.3}
            - {type: wall, x0: 0, y0: 0, x1: 1, y1: 1}
        """,
    )
    with pytest.raises(WorldError) as caught:
        load_world(path)
    lines = [error.line for error in caught.value.errors]
    assert lines == [line_of(path, "colour"), line_of(path, "boxes"), line_of(path, "hieght_m")]
    assert caught.value.errors[1].suggestions == ("box",)
    assert caught.value.errors[2].suggestions[0] == "height_m"
    assert "did you mean box?" in str(caught.value)


def test_a_world_mapping_from_the_tree_loader_or_a_plain_dict() -> None:
    data, errors = parse_yaml("world:\n  size_m: [3, 3]\n  features: [{type: gap}]\n", "m.yaml")
    assert not errors
    with pytest.raises(WorldError, match="needs x, y, length_m, width_m, depth_m") as caught:
        world_from_yaml(data["world"], "m.yaml")
    assert str(caught.value.where) == "m.yaml:3:14"
    assert world_from_yaml({"size_m": [3, 3]}, "inline", M4Config()).is_free(1.5, 1.5)
