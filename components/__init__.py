"""Physics units of the light-duty EV (one module per unit) and the controllers.

Built-in unit names (``type = "motor"`` in a scenario) are declared as entry points in
``pyproject.toml`` (group ``ldevsim.units``) and resolved by ``master.registry``.  The modules of
``compiled.MODULES`` run compiled when the install built them and their source has not changed
since (``components/compiled.py``).
"""
from .compiled import install as _install_compiled

_install_compiled(__name__, __path__[0])
