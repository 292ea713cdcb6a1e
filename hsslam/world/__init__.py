"""Worlds: occupancy grids, ROS map I/O, the hyper-symmetric world generator, test worlds."""

from hsslam.world.analytic import plus_world, ring_world, room_world, t_world
from hsslam.world.grid import FREE, OCCUPIED, UNKNOWN, OccupancyGrid
from hsslam.world.hse import Alley, HSELayout, hse, hse_layout, render_hse
from hsslam.world.mapio import load_map, save_map

__all__ = [
    "FREE",
    "OCCUPIED",
    "UNKNOWN",
    "Alley",
    "HSELayout",
    "OccupancyGrid",
    "hse",
    "hse_layout",
    "load_map",
    "plus_world",
    "render_hse",
    "ring_world",
    "room_world",
    "save_map",
    "t_world",
]
