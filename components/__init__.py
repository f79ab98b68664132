"""Physics of the 17-DOF super high-speed elevator ride-vibration model.

Plain numpy/scipy, free of FMI: speed profile, aerodynamic load, rail
excitation, Hertz roller contact, the 17-DOF car--roller model and the
Newmark-beta stepper. The FMUs in :mod:`fmus` and the master in :mod:`cosim`
are layers over this package.
"""

__version__ = "0.1.0"
