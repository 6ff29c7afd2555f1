"""``crowdfv validate standard``: RiMEA tests 1, 6, 9 and 12 and NIST TN 1822 test 5.2.

One module per case on the scenes of ``examples/standard/``, each with its pass criterion and a
function ``run(quick, runs, say) -> rows`` (:data:`CASES`): :mod:`~.rimea01`, :mod:`~.rimea06`,
:mod:`~.rimea09`, :mod:`~.rimea12`, :mod:`~.nist_5_2`; :mod:`~.suite` runs them
(:func:`standard_validation`) and prints and writes the result.
"""

from .suite import CASES, STANDARD_COLUMNS, STANDARD_RUNS, format_standard, standard_validation, write_standard

__all__ = ["CASES", "STANDARD_COLUMNS", "STANDARD_RUNS", "format_standard", "standard_validation", "write_standard"]
