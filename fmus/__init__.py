"""The FMUs: FMI 2.0 and 3.0 co-simulation, as thin pythonfmu adapters over :mod:`components`
(the Python FMUs) and as their native C builds (:mod:`fmus.native_build`, ``fmus/native/``)."""
