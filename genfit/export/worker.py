"""The CAD exporters made ready while the fit runs: a child process that imports build123d, OCP and
the exporters, then waits for the result and writes the CAD files.

On this 2-core machine importing build123d takes ~2.6 s and the rest of the first STEP write ~1.3 s
(importing jax for the canonical primitives; a second write takes 0.03 s); the fit leaves a core
idle for much of that, so `genfit fit` no longer waits for either. `Prepared.export` returns None when the worker cannot do the job (it failed to start,
died, or an exporter raised): the caller then exports in its own process, so a failure shows with
the same message and exit code as without the worker. GENFIT_EXPORT_WORKER=0 turns it off.

Protocol: one JSON line on stdin ({"result", "formats", "outdir", "plane_size"}), one JSON line
back on the worker's original stdout ({"written": {format: path}} or {"error": text}); the
worker's own fd 1 goes to stderr, so OCCT's statistics cannot corrupt it.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

CAD_FORMATS = ("step", "gltf", "ifc")
_WRITERS = {"step": ("genfit.export.step", "write_step", "model.step"),
            "gltf": ("genfit.export.gltf", "write_gltf", "model.glb"),
            "ifc": ("genfit.export.ifc", "write_ifc", "model.ifc")}


def _writer(fmt: str):
    import importlib
    mod, name, _ = _WRITERS[fmt]
    return getattr(importlib.import_module(mod), name)


def _warm_up(formats: list[str]) -> None:
    """Import what the formats asked for need (build123d, OCP, and jax through the canonical
    primitives): the whole of the first write's cost. (A throw-away write would change the ids
    OCCT numbers the next file's entities with.)"""
    import build123d  # noqa: F401
    import genfit.compiler.cad  # noqa: F401
    for fmt in formats:
        _writer(fmt)


def main() -> None:
    try:
        os.nice(10)  # the fit's own threads come first; the worker has until the fit ends
    except (AttributeError, OSError):
        pass
    proto = os.fdopen(os.dup(1), "w")
    os.dup2(2, 1)
    formats = [f for f in sys.argv[1:] if f in CAD_FORMATS]
    try:
        _warm_up(formats)
    except Exception:  # noqa: BLE001  the real export will meet the same problem and report it
        pass
    line = sys.stdin.readline()
    if not line:
        return  # the fit failed or was interrupted: nothing to write
    try:
        from genfit.result import FitResult
        job = json.loads(line)
        result = FitResult.from_dict(job["result"])
        out = Path(job["outdir"])
        written = {f: str(_writer(f)(result, out / _WRITERS[f][2], job["plane_size"])) for f in job["formats"]}
        reply = {"written": written}
    except Exception as e:  # noqa: BLE001  reported back; the caller exports again in its own process
        reply = {"error": f"{type(e).__name__}: {e}"}
    proto.write(json.dumps(reply) + "\n")
    proto.flush()


class Prepared:
    """A worker for the CAD formats among `formats`, started by `start` (not at all if there are
    none or GENFIT_EXPORT_WORKER=0). Use as a context manager: leaving it stops the worker."""

    def __init__(self, formats):
        self.formats = [f for f in formats or () if f in CAD_FORMATS]
        self.proc = None

    def start(self) -> "Prepared":
        if self.proc is not None or not self.formats or \
                os.environ.get("GENFIT_EXPORT_WORKER", "1") in ("0", "no", "false"):
            return self
        root = str(Path(__file__).resolve().parents[2])
        env = {**os.environ, "PYTHONPATH": os.pathsep.join([root, os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep)}
        try:
            self.proc = subprocess.Popen([sys.executable, "-m", "genfit.export.worker", *self.formats],
                                         stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                                         env=env, text=True)
        except OSError:
            self.proc = None
        return self

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self) -> None:
        """Stop the worker: at once if it has no job (the fit failed), else once it has replied."""
        proc, self.proc = self.proc, None
        if proc is None:
            return
        try:
            if proc.poll() is None:
                proc.kill()
            proc.wait(timeout=1)
        except (OSError, subprocess.TimeoutExpired):
            pass
        for f in (proc.stdin, proc.stdout):
            try:
                f.close()
            except OSError:
                pass

    def export(self, result, outdir: Path, plane_size: float) -> dict[str, Path] | None:
        """The CAD files written by the worker ({format: path}), or None if it could not."""
        if self.proc is None or self.proc.poll() is not None:
            return None
        from genfit.result import _jsonable
        job = {"result": result.to_dict(), "formats": self.formats, "outdir": str(Path(outdir).resolve()),
                "plane_size": plane_size}
        try:
            self.proc.stdin.write(json.dumps(job, allow_nan=False, default=_jsonable) + "\n")
            self.proc.stdin.flush()
            reply = json.loads(self.proc.stdout.readline() or "{}")
        except (OSError, ValueError):
            reply = {}
        finally:
            self.close()
        written = reply.get("written")
        if not isinstance(written, dict) or set(written) != set(self.formats):
            return None
        return {f: Path(outdir) / _WRITERS[f][2] for f in self.formats}


if __name__ == "__main__":
    main()
