"""The fitter: robust objective, global search, gradient polish, uncertainty. Knows no language."""
