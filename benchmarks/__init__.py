"""The benchmark suite behind ``make bench`` (``python -m benchmarks.run``).

Each figure of the suite is one function registered with :func:`harness.figure`; it measures
its numbers *and* its baseline in the same run (repeated samples, median and p99) and returns
:class:`harness.Row` objects plus a details section (method, profile, what stands in the way
of a missed target). The CLI imports every module of `FIGURE_MODULES`, runs the registered
figures in order, prints them and writes BENCHMARKS.md with the machine described.

To add figures (the DDS rows, say): write a module with functions decorated by
``@figure('name', title=..., order=...)`` and add its import path to `FIGURE_MODULES`.
Nothing here is part of ``make test``: timing is never asserted in the unit suite.
"""

FIGURE_MODULES = [
    'benchmarks.law_figures',
    'benchmarks.motion_start',
    'benchmarks.core_figures',
    'benchmarks.plant_figures',
    'benchmarks.bag_figures',
    'benchmarks.dds_figures',
    'benchmarks.delay_figures',
]
