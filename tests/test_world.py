"""The simulated world: seeded, its scenarios feasible, the ditch where it should be."""

from __future__ import annotations

import numpy as np
import pytest

from offroad.mapping import inflated
from offroad.planner import FREE, OCCUPIED, DStarLite, OccupancyGrid
from offroad.sim.world import (
    DRIVABLE,
    SCENARIOS,
    Terrain,
    World,
    build,
    make_world,
    scenario,
)


@pytest.fixture(scope="module")
def plain() -> World:
    return make_world(0)


@pytest.fixture(scope="module")
def ditched() -> World:
    return make_world(0, ditch=True)


def truth_grid(world: World) -> OccupancyGrid:
    """The world's true drivability on the map's 600 x 600 grid (world sample (i, j) is cell
    (j - 50, i - 50)), obstacles grown by half the vehicle's width."""
    ok = np.isin(world.terrain, list(DRIVABLE)) & ~world.hazard
    cells = np.where(ok, FREE, OCCUPIED).astype(np.uint8)[50:650, 50:650]
    return inflated(OccupancyGrid.from_array(cells), 0.8)


def test_same_seed_same_world(plain: World) -> None:
    again = make_world(0)
    assert np.array_equal(plain.height, again.height)
    assert np.array_equal(plain.terrain, again.terrain)
    assert np.array_equal(plain.obstacles.rock_centre, again.obstacles.rock_centre)
    other = make_world(1)
    assert not np.array_equal(plain.terrain, other.terrain)


def test_world_covers_the_grid(plain: World) -> None:
    assert plain.size * plain.resolution == pytest.approx(140.0)
    assert plain.origin == (-10.0, -10.0)
    # hills gentle enough to drive, classes all present
    assert plain.slope_limit < 0.35
    present = set(np.unique(plain.terrain))
    for t in (Terrain.DIRT, Terrain.PATCHY_GRASS, Terrain.TALL_GRASS, Terrain.BUSH, Terrain.WATER):
        assert t in present
    assert len(plain.obstacles.rock_centre) > 100 and len(plain.obstacles.tree_base) > 100


@pytest.mark.parametrize("name", SCENARIOS)
def test_scenarios_start_and_end_on_trail_and_are_feasible(name: str) -> None:
    world, scen = build(name, 0)
    grid = truth_grid(world)
    for pose in (scen.start, scen.goal):
        assert 0 < pose[0] < 120 and 0 < pose[1] < 120
        assert world.terrain_at(pose[0], pose[1]) in DRIVABLE
        assert not world.hazard_at(pose[0], pose[1])
    s, g = grid.world_to_cells(np.array([scen.start[:2], scen.goal[:2]]))
    plan = DStarLite(grid, s, g).plan()
    straight = np.hypot(*(np.array(scen.goal[:2]) - scen.start[:2]))
    assert straight <= plan.cost < 3 * straight


def test_ditch_cuts_trail_a_and_trail_c_goes_round(ditched: World, plain: World) -> None:
    scen = scenario("ditch", ditched)
    cut = np.argwhere(ditched.hazard & ~plain.hazard)
    assert len(cut) > 100
    ys = ditched.origin[1] + (cut[:, 0] + 0.5) * ditched.resolution
    assert abs(float(np.median(ys)) - 75.0) < 2.0
    # the ditch looks like the trail (dirt) where it crosses it: only geometry tells
    on_a = ditched.terrain[cut[:, 0], cut[:, 1]]
    assert (on_a == Terrain.DIRT).any()
    depth = plain.height[cut[:, 0], cut[:, 1]] - ditched.height[cut[:, 0], cut[:, 1]]
    assert depth.max() == pytest.approx(0.8, abs=1e-3)
    # with the ditch, the way round (trail C) is longer than straight along A
    g_plain, g_ditch = truth_grid(plain), truth_grid(ditched)
    s, g = g_plain.world_to_cells(np.array([scen.start[:2], scen.goal[:2]]))
    direct = DStarLite(g_plain, s, g).plan().cost
    around = DStarLite(g_ditch, s, g).plan().cost
    assert around > direct + 5.0


def test_bad_arguments() -> None:
    with pytest.raises(ValueError, match="^seed"):
        make_world(-1)
    with pytest.raises(ValueError, match="^resolution"):
        make_world(0, resolution=0.0)
    with pytest.raises(ValueError, match="^scenario"):
        build("nowhere")
