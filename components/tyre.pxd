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
# wheel_step: every local is a C double; _exp (math.exp) and math.nan stay Python objects, so
# the Burckhardt branch still raises OverflowError where pure Python does (it cannot: the
# argument is -c2 |s| <= 0 for c2 >= 0).  Divisions keep their ZeroDivisionError checks.
import cython

@cython.locals(fmax=cython.double, lo=cython.double, hi=cython.double, w=cython.double, hr=cython.double,
               ht=cython.double, d=cython.double, rd=cython.double, top=cython.double, rv=cython.double,
               k3=cython.double, f=cython.double, adx=cython.double, adx_old=cython.double, rw=cython.double,
               s=cython.double, ds=cython.double, z=cython.double, df=cython.double, az=cython.double,
               y=cython.double, a=cython.double, e=cython.double, g=cython.double, ag=cython.double,
               dg=cython.double, q=cython.double, wn=cython.double, dx=cython.double, w1=cython.double)
cpdef tuple wheel_step(double w0, double torque, double v, double fz, double h, double r, double j, double eps,
                       bint brush, double mu, double theta, double c1, double c2, double c3, double tol=*)
