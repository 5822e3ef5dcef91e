"""Statistics the studies share: intervals of paired differences, tests of a mean against a
floor, effects that must hold for every tuning of a controller, and Holm's correction for
the number of cells a table compares (:mod:`cosim.stats.inference`)."""
