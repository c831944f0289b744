"""The model IR (frozen dataclasses) and its semantic checks."""
