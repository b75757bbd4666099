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
#
# longitudinal_step: w (= math.sqrt(...), a Python float) is deliberately left untyped, so that
# (v0 / w) ** 2 stays a Python float power and still raises OverflowError where pure Python does
# (with w a C double it would be C pow(), inf instead of the exception).
import cython

@cython.locals(l=cython.double, b=cython.double, g=cython.double, front=cython.double, rear=cython.double,
               left=cython.double, right=cython.double, n=cython.double, d_long=cython.double,
               d_lat=cython.double, f_axle=cython.double, r_axle=cython.double)
cpdef tuple normal_loads(double mass, double cg_x, double cg_y, double cg_h, double a, double grade, double bank,
                         double curvature, double v, p, tuple shares=*)

@cython.locals(acc=cython.double, q=cython.double, u=cython.double, th=cython.double,
               r=cython.double, v1=cython.double, s=cython.double, phi0=cython.double, tn=cython.double,
               z=cython.double)
cpdef tuple longitudinal_step(double v0, double force, double c2, double m_eq, double h)
