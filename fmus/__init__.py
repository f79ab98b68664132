"""FMI 2.0 co-simulation FMUs (pythonfmu) as thin adapters over :mod:`components`."""
