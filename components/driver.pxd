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
import cython

@cython.locals(f=cython.double)
cpdef double feed_forward_force(double v_ref, double a_ref, double mass, p)

@cython.locals(r=cython.double, tmax=cython.double, tmin=cython.double, e=cython.double, u_ff=cython.double,
               ki=cython.double, z_next=cython.double, u=cython.double, zi=cython.double, f=cython.double)
cpdef tuple driver_law(double z, double v_ref, double a_ref, double v, double mass, double h, p)
