"""What a fresh process need not import: numpy.f2py, which scipy's array-API layer pulls in
(scipy._lib.array_api_compat copies numpy's namespace by getattr, and numpy imports f2py on that
first access): 0.12 s of scipy.linalg's 0.5 s import here, in every fit, for a module genfit
never uses. It is put in place as a lazy module (importlib.util.LazyLoader) that loads on its
first attribute access, so anyone who does use it gets the real one."""
from __future__ import annotations

import importlib.util
import sys


def defer_f2py() -> None:
    if "numpy.f2py" in sys.modules:
        return
    import numpy
    if "f2py" in vars(numpy):
        return
    try:
        spec = importlib.util.find_spec("numpy.f2py")
        if spec is None or spec.loader is None:
            return
        spec.loader = importlib.util.LazyLoader(spec.loader)
        mod = importlib.util.module_from_spec(spec)
        sys.modules["numpy.f2py"] = mod
        spec.loader.exec_module(mod)
        numpy.f2py = mod  # numpy's __getattr__ would import it again
    except Exception:  # noqa: BLE001  an unusual numpy: import it the usual way when asked
        sys.modules.pop("numpy.f2py", None)
        vars(numpy).pop("f2py", None)
