"""Where the coordinator opens the fingers over a place in a box (coordinator_node.release_height_m)."""
import pytest

from cube_sorter_planner.coordinator_node import RELEASE_ABOVE_WALL_M, release_height_m

SIZE, WALL, FLOOR = 0.04, 0.05, 0.005


def test_a_floor_place_is_released_above_the_walls():
    place_z = FLOOR + SIZE / 2
    z = release_height_m(place_z, SIZE, WALL, FLOOR)
    assert z - SIZE / 2 == pytest.approx(FLOOR + WALL + RELEASE_ABOVE_WALL_M)   # bottom just over the walls


def test_a_second_level_place_is_released_above_its_neighbours():
    place_z = FLOOR + 1.5 * SIZE            # standing on a floor cube
    z = release_height_m(place_z, SIZE, WALL, FLOOR)
    # the bottom clears the top of cubes on its own level (as high as this one will stand)
    assert z - SIZE / 2 == pytest.approx(place_z + SIZE / 2 + RELEASE_ABOVE_WALL_M)
    assert z - SIZE / 2 > FLOOR + WALL + RELEASE_ABOVE_WALL_M


def test_a_place_higher_than_the_release_is_kept():
    assert release_height_m(0.5, SIZE, WALL, FLOOR) >= 0.5
