"""Data flows one way: the fitter never imports the language or the compiler; the language never
imports numpy or jax."""
import subprocess
import sys


def _loaded(module: str) -> set[str]:
    code = f"import sys, {module}; print('\\n'.join(sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    return set(out.split())


def test_fit_knows_no_language():
    mods = _loaded("genfit.fit.run")
    assert not {m for m in mods if m.startswith(("genfit.grammar", "genfit.genmodel", "genfit.compiler",
                                                   "genfit.export", "build123d"))}


def test_language_has_no_numerics():
    mods = _loaded("genfit.load")
    assert not {m for m in mods if m.split(".")[0] in ("numpy", "jax", "build123d")}


def test_fit_path_imports_no_scipy_optimize():
    """scipy.optimize (~0.9 s of a fresh process, most of it scipy's own) is imported where the
    polish and the moves first need it, or by fit.warm's thread while a long search runs; and
    scipy.spatial where the noise is measured, not before."""
    mods = _loaded("genfit.fit.run, genfit.fit.match, genfit.commands, genfit.cli")
    assert not {m for m in mods if m.startswith(("scipy.optimize", "scipy.spatial"))}


def test_numpy_f2py_stays_unloaded_until_used():
    """genfit.startup: scipy's array-API layer asks numpy for f2py (0.12 s to import), a lazy module
    answers; a caller who uses f2py gets the real one."""
    code = ("import sys, genfit.fit.run, scipy.linalg, scipy.optimize, scipy.spatial, numpy; "
            "print('numpy.f2py.crackfortran' in sys.modules); print(numpy.f2py.run_main.__module__); "
            "print('numpy.f2py.crackfortran' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["False", "numpy.f2py.f2py2e", "True"]
