"""The elevator application on top of the generic master :mod:`cosim`.

* :mod:`elevator_cosim.cli` -- the ``elevator-cosim`` command line;
* :mod:`elevator_cosim.resolver` -- ``builtin:`` FMUs (built on first use) and the shipped scenarios;
* :mod:`elevator_cosim.study` -- the paper comparison and parameter sweeps;
* :mod:`elevator_cosim.plots` -- figures of runs and studies;
* :mod:`elevator_cosim.engine` -- the run engine (in-process or Dask) for ensembles and sweeps;
* :mod:`elevator_cosim.paper_study`, :mod:`elevator_cosim.report` -- the paper comparison as an
  ensemble study and its report;
* :mod:`elevator_cosim.ride_quality` -- ride quality of any results file.

``cosim`` knows nothing of this package: the ``builtin:`` scheme reaches it
through the ``cosim.fmu_schemes`` entry point declared in ``pyproject.toml``.
"""
