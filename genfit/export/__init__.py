"""Exporters: read a FitResult, write a format. They never run the fitter."""
