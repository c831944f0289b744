"""Photogrammetric cloud to clean mesh (paper 3): denoise, triangulate, regularize, compare."""
