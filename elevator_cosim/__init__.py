"""Study tools of elevator-cosim: the run engine (Dask), the paper comparison as an ensemble study,
its report, and ride-quality evaluation of any results file."""
