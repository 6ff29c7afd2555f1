"""Exact and semi-exact reference solutions for the hard-congestion crowd model.

Every function here is written from the equations of Maury, Roudneff-Chupin and
Santambrogio (2010), section 5 ("Illustration: a convergent corridor"), and is
independent of the finite-volume solver, so that simulations can be compared to it.

Units and scaling
-----------------
Densities are in persons/m^2 (persons/m in 1D), lengths in metres, times in seconds.
The paper works with ``rho_max = 1`` and unit desired speed; a general problem maps to
it with ``r0 = rho0 / rho_max`` and the scaled time ``speed * t`` (lengths unchanged).
Masses of the normalised problem are multiplied by ``rho_max`` to give persons.

Contents
--------
One module per exact case; each also holds ``errors(sim, samples)``, the errors of a
simulation snapshot of its scene in ``examples/verification/`` against it.

:mod:`~crowdfv.verification.wall` (1D wall)
    :func:`wall_front`, :func:`wall_density`.
:mod:`~crowdfv.verification.disk` (disk, everyone walks to the centre, no exit)
    :func:`disk_front`, :func:`disk_density`, :func:`disk_cumulative_mass`,
    :func:`exact_mass_disk`, :func:`disk_recurrence` (the paper's minimizing-movement
    recurrence, exact at ``t = k tau``).
:mod:`~crowdfv.verification.annulus` (annulus with the exit on the inner circle: convergent corridor)
    :func:`annulus_solution`, :class:`AnnulusSolution`, :func:`exact_mass_annulus`,
    :func:`packed_ring_emptying_time` (closed form of phase (iii)),
    :func:`annulus_recurrence`, :class:`AnnulusRecurrence` (discrete minimizing movement with
    exit, the radius ``r_e`` solved from its first-order optimality condition),
    :func:`logarithmic_mean`, :func:`door_bound_flow`.
:mod:`~crowdfv.verification.funnel` (wedge of the annulus, exit arc on the inner circle)
    :func:`annulus_sector`.
:mod:`~crowdfv.verification.corridor` (straight corridor)
    :func:`corridor_evacuated`, :func:`corridor_outflow`.
:mod:`~crowdfv.verification.metrics` (comparison tools and error functionals)
    :func:`radial_profile`, :func:`radial_w1`, :func:`radial_w1_binned`, :data:`METRICS`.
:mod:`~crowdfv.verification.study`
    the convergence study that ``crowdfv verify`` runs (imports the solver; not imported here,
    so that the references stay independent of it).
"""

from .annulus import (
    AnnulusRecurrence,
    AnnulusSolution,
    annulus_recurrence,
    annulus_solution,
    door_bound_flow,
    exact_mass_annulus,
    logarithmic_mean,
    packed_ring_emptying_time,
)
from .corridor import corridor_evacuated, corridor_outflow
from .disk import disk_cumulative_mass, disk_density, disk_front, disk_recurrence, exact_mass_disk
from .funnel import annulus_sector
from .metrics import radial_profile, radial_w1, radial_w1_binned
from .wall import wall_density, wall_front

__all__ = [
    "AnnulusSolution",
    "AnnulusRecurrence",
    "annulus_recurrence",
    "annulus_sector",
    "annulus_solution",
    "corridor_evacuated",
    "corridor_outflow",
    "disk_cumulative_mass",
    "disk_density",
    "disk_front",
    "disk_recurrence",
    "door_bound_flow",
    "exact_mass_annulus",
    "exact_mass_disk",
    "logarithmic_mean",
    "packed_ring_emptying_time",
    "radial_profile",
    "radial_w1",
    "radial_w1_binned",
    "wall_density",
    "wall_front",
]
