# Augmenting declarations for Cython (pure-Python mode): this file only declares C types for
# functions of the .py module next to it; the .py source is the code, unchanged, and runs as
# plain Python when the module is not compiled.  Compiled with these declarations the results
# are bit-for-bit identical to pure Python: checked by running scenarios/in_udc.toml (TA and
# --set units.controller.type=ctd, brush and burckhardt tyres), in_udc_stepwise.toml, dlc.toml
# and dlc_snow.toml pure and compiled (-ffp-contract=off, language_level=3, cdivision off) and
# comparing timeseries.csv byte for byte (cmp), plus the test suite on the compiled build.
# Only scalar callers exist (grep components/ master/ fmus/ benchmarks/ tests/): a typed
# double argument accepts float, int and numpy float64, and raises TypeError for an array
# or None.  math.* calls stay calls of Python's math module (same errors as pure Python).
#
# wheel_torque_average's drag argument is untyped in the .py (Cython cannot match a .pxd
# signature to 'drag: float | None = None').
import cython

@cython.locals(tf=cython.double)
cpdef tuple drag_torques(double omega_m, p)

@cython.locals(g=cython.double)
cpdef double wheel_torque(double torque_motor, double omega_motor, p)

@cython.locals(d=cython.double, kt=cython.double, i_c=cython.double, tau=cython.double, i_ss=cython.double,
               d0=cython.double, t_c=cython.double, q1=cython.double, tt1=cython.double, tt2=cython.double)
cpdef double wheel_torque_average(double i0, double i1, double q, double h, double voltage, double omega_m,
                                  p, drag=*)

@cython.locals(tau=cython.double, i_ss=cython.double, d0=cython.double, s=cython.double, lim=cython.double,
               ratio=cython.double, t_hit=cython.double, a=cython.double, g1=cython.double, q=cython.double,
               q2=cython.double, w_in=cython.double, r=cython.double)
cpdef tuple armature_step(double i0, double voltage, double omega_m, double h, double ra, double la, double kb,
                          double i_max)
