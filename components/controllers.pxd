# Augmenting declarations for Cython (pure-Python mode): this file only declares C types for
# functions of the .py module next to it; the .py source is the code, unchanged, and runs as
# plain Python when the module is not compiled.  Compiled with these declarations the results
# are bit-for-bit identical to pure Python.  How that is checked: scenarios/in_udc.toml (TA, and
# --set units.controller.type=ctd, and both tyres --set ...parameters.model=burckhardt),
# in_udc_stepwise.toml, dlc.toml and dlc_snow.toml run pure and compiled (-ffp-contract=off,
# language_level=3, cdivision off) give byte-identical timeseries.csv (cmp); the test suite passes
# on the compiled build; and each declared function, called compiled and pure on random and edge
# float inputs (0, -0.0, +-inf, NaN, 1e+-300), returns the same bits and raises the same
# exceptions, except that where two NaNs meet the sign bit of the resulting NaN may differ (the C
# compiler may swap the operands of a commutative operation; NaN either way, the CSV writes 'nan';
# the untyped compiled build does the same).  With int or numpy float64 arguments it behaves
# exactly like the untyped compiled build, whose float-annotated arguments are C doubles already
# (ints become floats; a numpy scalar division by zero raises ZeroDivisionError instead of
# warning).  Callers (components/, master/, fmus/, benchmarks/, tests/) pass scalars only; an
# array or None raises TypeError.  math.* calls stay calls of Python's math module, so they raise
# where pure Python raises.
#
# coefficient_split's two-argument min()/max() are inlined by Cython as "keep the first unless the
# second is strictly smaller/greater", which is what the builtins do (NaN included).
import cython

@cython.locals(half=cython.double)
cpdef tuple equal_split(double torque_demand, double torque_max_per_wheel)

@cython.locals(tmax=cython.double, t=cython.double, tl=cython.double, tr=cython.double)
cpdef tuple coefficient_split(double torque_demand, double p, double torque_max_per_wheel, bint literal=*)

@cython.locals(tot=cython.double, p=cython.double, tl=cython.double, tr=cython.double)
cpdef tuple ta_allocation(double torque_demand, double v, double fz_left, double fz_right, lookup, double p_ctd,
                          double torque_max_per_wheel, bint literal)
