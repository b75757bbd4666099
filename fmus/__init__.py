"""FMI 2.0 co-simulation FMUs of ldevsim's plant units.

- ``fmus.export``: one native unit class -> one FMU (pythonfmu), reproducibly (same sources ->
  byte-identical FMU), with a complete model description (units, dependencies);
- ``fmus.sources``: what an FMU carries (the unit's modules, data, fresh compiled physics);
- ``fmus.build``: the plant FMUs (``ldevsim build-fmus``), into ``fmus/build/`` by default;
- ``fmus.plant``: ``fmu_unit_factory()`` for ``ldevsim run SCENARIO --plant fmu``;
- ``fmus.runtime``: the slave template that runs inside each FMU and wraps the unit class;
- ``fmus/shim.c``: the C layer of the linux64 binary (FMI error statuses, loading without Python,
  fmi2GetReal/SetReal/DoStep served on the slave's objects);
- ``fmus.siunits``: unit strings -> SI base-unit exponents for ``<UnitDefinitions>``;
- ``fmus.commands``: registers the ``build-fmus`` subcommand with ``master.cli``;
- ``fmus.bench``: cost per step of the FMUs against the native units (``python -m fmus.bench``).

Dependencies point one way: this package builds on ``master``'s unit interface and on the
unit classes of ``components``; neither knows of it.
"""
