"""Validation: measured bottleneck flows and the standard evacuation test cases (``crowdfv validate``).

Two studies (:mod:`~crowdfv.validation.kretz`, :mod:`~crowdfv.validation.standard`), each a pure
function that runs the models (:mod:`~crowdfv.validation.models`) and returns rows;
printing and files are separate (:func:`format_kretz`, :func:`write_kretz`,
:func:`format_standard`, :func:`write_standard`).

``kretz`` (:func:`kretz_validation`)
    The flows measured by Kretz, Grünebohm & Schreckenberg (J. Stat. Mech.
    2006, P10014) through bottlenecks of width b = 0.4-1.2 m, against the
    scene ``examples/validation/bottleneck.toml`` (a waiting crowd in a room
    in front of a 0.4 m long corridor of width b, the exit right behind it;
    :func:`bottleneck_scene` varies b) for three models: the continuum seed
    model (exits without capacity), the continuum model with one door
    capacity fitted to the data (:func:`fit_capacity`) and the floor-field
    automaton (several seeds).
``standard`` (:func:`standard_validation`)
    RiMEA tests 1, 6, 9 and 12 and NIST TN 1822 test 5.2 on the scenes of
    ``examples/standard/``, each with its pass criterion (:data:`CASES`).

How flows are measured
----------------------
The *steady flow* of a run (:func:`steady_flow`) is the slope of the
evacuated count between the times at which 10 % and 60 % of the initial
crowd have left: ``0.5 N / (t60 - t10)``, the crossing times interpolated
linearly between samples (every step of either model). It leaves out the
start (the first persons reach the door) and the tail (the room empties and
the jam dissolves). The *peak flow* (:func:`peak_flow`, NIST 5.2) is the
largest mean flow over any 1 s window.

Door widths on the grids
------------------------
The continuum grid (0.1 m; 0.2 m with ``--quick``) represents every
bottleneck of the data exactly (:func:`door_width`, the faces between exit
and floor cells, is checked to equal b). The automaton keeps its 0.4 m
lattice (one person per cell, 6.25 persons/m^2: a smaller cell would change
the model, not only its resolution); a lattice cell that a wall touches is
solid, so its bottleneck is b rounded *down* to whole cells (0.4-0.7 m ->
0.4 m, 0.8-1.0 m -> 0.8 m, 1.2 m -> 1.2 m), reported as ``ca_width_m``.
Every edge of the bottleneck scene lies on multiples of 0.4 m so that
nothing else is rounded.

Examples
--------
>>> round(steady_flow([0, 1, 2, 3], [0, 2, 4, 6], total=6.0), 12)
2.0
>>> fit_capacity([0.5, 1.0], [1.0, 2.0])
2.0
"""

from .flows import FLOW_WINDOW, crossing_time, door_width, fit_capacity, peak_flow, steady_flow
from .kretz import (
    BOTTLENECK_TOML,
    DATA_FILE,
    KRETZ_COLUMNS,
    bottleneck_scene,
    default_data_path,
    format_kretz,
    kretz_validation,
    plot_kretz,
    read_kretz,
    write_kretz,
)
from .models import Curve, run_automaton, run_continuum
from .standard import CASES, STANDARD_COLUMNS, format_standard, standard_validation, write_standard

__all__ = [
    "BOTTLENECK_TOML", "DATA_FILE", "default_data_path", "read_kretz", "fit_capacity", "crossing_time", "steady_flow",
    "peak_flow", "door_width", "bottleneck_scene", "Curve", "run_continuum", "run_automaton", "kretz_validation",
    "format_kretz", "write_kretz", "plot_kretz", "CASES", "standard_validation", "format_standard",
    "write_standard", "KRETZ_COLUMNS", "STANDARD_COLUMNS", "FLOW_WINDOW",
]
