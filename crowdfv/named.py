"""Named rooms and exits: persons out through each named exit, persons inside each named room.

Exits and floor shapes may carry a ``name`` (``name = "stair A"``, or a
plan's names). Shapes with the same name are one exit (or one room). The
simulation splits what leaves the floor each step by the exit cell it
leaves through, exactly as it adds it up: what uncapped exit cells absorb
after the transport, what the pressure pushes through the faces of floor
cells onto uncapped exit cells, and what capped exits let through. A room
is the floor cells whose centre lies in one of its shapes (a cell in two
rooms counts in the first).

Examples
--------
>>> from crowdfv.scene import parse_scene
>>> from crowdfv.grid import build_grid
>>> s = parse_scene({"domain": {"bounds": [0, 0, 4, 2], "cell": 0.5,
...     "floor": [{"rect": [0, 0, 2, 2], "name": "west"}, {"rect": [2, 0, 4, 2]}],
...     "exit": [{"rect": [3.5, 0, 4, 1], "name": "A"}, {"rect": [3.5, 1, 4, 2], "name": "A"}]},
...     "run": {"t_end": 1}})
>>> acc = NamedAccounts.build(s, build_grid(s))
>>> acc.exit_names, acc.room_names, acc.columns
(('A',), ('west',), ('evacuated_A', 'inside_west'))
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["NamedAccounts"]


def _unique(names):
    return tuple(dict.fromkeys(n for n in names if n is not None))


@dataclass(frozen=True, eq=False)
class NamedAccounts:
    exit_names: tuple[str, ...]
    room_names: tuple[str, ...]
    #: per flat cell: index of its named exit (-1: none)
    exit_of: np.ndarray
    #: per flat cell: index of its named room (-1: none)
    room_of: np.ndarray
    #: per cell ``(ny, nx, n_exits)``: faces of a floor cell onto uncapped cells of each named exit
    exit_faces: np.ndarray

    @property
    def columns(self):
        """Extra ``timeseries.csv`` columns, after the standard ones."""
        return tuple(f"evacuated_{n}" for n in self.exit_names) + tuple(f"inside_{n}" for n in self.room_names)

    @classmethod
    def build(cls, scene, grid):
        """The named exits and rooms of ``scene`` on ``grid``; None when nothing is named."""
        d = scene.domain
        exits = d.all_exit
        rooms = d.rooms
        exit_names = _unique(e.name for e in exits)
        room_names = _unique(n for n, _ in rooms)
        if not exit_names and not room_names:
            return None
        exit_of = np.full(grid.shape, -1)
        for e in exits:
            if e.name is None:
                continue
            cells = e.shape.contains(grid.xc, grid.yc) & grid.exit & (exit_of < 0)
            exit_of[cells] = exit_names.index(e.name)
        room_of = np.full(grid.shape, -1)
        for name, shape in rooms:
            cells = shape.contains(grid.xc, grid.yc) & grid.floor & (room_of < 0)
            room_of[cells] = room_names.index(name)
        floor = grid.floor
        faces = np.zeros(grid.shape + (len(exit_names),))
        uncapped = grid.exit & ~grid.capped
        for k in range(len(exit_names)):
            ex = uncapped & (exit_of == k)
            f = faces[..., k]
            f[:, :-1] += floor[:, :-1] & ex[:, 1:]
            f[:, 1:] += floor[:, 1:] & ex[:, :-1]
            f[:-1, :] += floor[:-1, :] & ex[1:, :]
            f[1:, :] += floor[1:, :] & ex[:-1, :]
        return cls(exit_names, room_names, exit_of.ravel(), room_of.ravel(),
                   faces.reshape(-1, len(exit_names)))

    def out_of_cells(self, cells, amounts):
        """Per named exit: the sum of ``amounts`` (density) over the flat exit ``cells``."""
        k = self.exit_of[cells]
        named = k >= 0
        return np.bincount(k[named], weights=amounts[named], minlength=len(self.exit_names))

    def out_of_pressure(self, cells, z):
        """Per named exit: what the pressure pushes from floor ``cells`` (flat) onto its cells (density)."""
        return z @ self.exit_faces[cells]

    def inside(self, rho, cell_area):
        """Persons in each named room."""
        k = self.room_of
        named = k >= 0
        return np.bincount(k[named], weights=rho.ravel()[named], minlength=len(self.room_names)) * cell_area
