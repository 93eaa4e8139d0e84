"""Independent reference solvers, for validating the CasADi models (not used by them).

Each is written with numpy/scipy only, in a formulation different from the package's on
purpose, and reads nothing of a `Problem` but its numbers:

* `shooting`: the tube by shooting on the Rucker & Webster (2011) equations (scipy);
* `chain`: the ball chain's energy and its equilibrium by unconstrained minimisation;
* `coupled`: the coupled model by a fixed-point iteration of the two.

They are slow (seconds per solve) and serve the tests (`tests/`) and the benchmarks
(`scripts/bench_tube.py`, `scripts/bench_hybrid.py`) as second methods.
"""
