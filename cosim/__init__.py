"""A generic FMI 2.0 and 3.0 co-simulation master over FMPy (knows FMUs only through FMI).

Layers, as in libcosim:

* :mod:`cosim.scenario` -- scenario files (TOML data, checked before any FMU is touched);
* :mod:`cosim.system` -- :func:`~cosim.system.resolve_system`, the one validation path,
  giving the frozen :class:`~cosim.system.ResolvedSystem` a run takes
  (:mod:`cosim.description` is the one modelDescription reader);
* :mod:`cosim.simulator` -- the interface between algorithm and FMI, implemented by
  :class:`cosim.slave.Slave`;
* :mod:`cosim.algorithm` -- fixed-step Gauss-Seidel / Jacobi, multi-rate, fixed-point loops;
* :mod:`cosim.execution` -- composes simulators, algorithm, the event manipulator and the
  :mod:`cosim.observers`;
* :mod:`cosim.ssp` -- SSP 1.0 export and import.

FMU names of the form ``scheme:name`` are resolved by entry points of the group
``cosim.fmu_schemes`` (the elevator application registers ``builtin``).
"""
