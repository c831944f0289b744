"""The examples' generator scripts, loadable by tests and benchmarks alike."""
from __future__ import annotations

from pathlib import Path

EXAMPLES = Path(__file__).resolve().parent


def load_example(name: str):
    """examples/NAME/generate.py as a module named NAME_generate: every example's script is
    called generate.py, so a plain import would give whichever was loaded first."""
    import importlib.util
    spec = importlib.util.spec_from_file_location(f"{name}_generate", EXAMPLES / name / "generate.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod
