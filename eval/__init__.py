"""Closed-loop evaluation, benchmarks and the ``birodiff`` command line."""
