"""Efficiency study of the hydrostatic transmission FMUs: the seed paper's
"digital" pump against the traditional supplies, over a duty cycle and a
parameter sweep.  Entry point: ``python -m study`` (see study.study)."""
