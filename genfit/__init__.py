"""genfit: fit generative models to 3D scans and export semantic CAD."""
__version__ = "0.1.0"
