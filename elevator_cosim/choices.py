"""Names the command-line parser offers, kept free of heavy imports (``--help`` stays fast).

:mod:`elevator_cosim.paper_study` defines what the names mean; a test checks both agree.
"""

#: designs of the paper comparison (see :func:`elevator_cosim.paper_study.paper_specs`)
DESIGNS = ("paired", "unpaired", "both")
#: names of :data:`elevator_cosim.paper_study.VARIANTS`, in their order
VARIANT_NAMES = ("ours", "printed_signs", "printed_matrices", "calibrated", "literal")
#: keys of :data:`components.metrics.AXIS_WEIGHTING` (ride-quality axes), sorted
AXES = ("horizontal", "vertical")
