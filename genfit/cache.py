"""Where genfit keeps what it builds once and loads in later runs: $GENFIT_CACHE_DIR/<kind>
(default ~/.cache/genfit/<kind>): the native kernels' sources and numba's machine code
(`native`), the model grammar's parse tables (`grammar`). JAX's compiled programs have their own
place (genfit.jaxcfg). GENFIT_NO_CACHE=1 (the CLI's `--no-cache`) turns every one of them off.
Standard library only: the language side uses it."""
from __future__ import annotations

import os
from pathlib import Path


def disabled() -> bool:
    return os.environ.get("GENFIT_NO_CACHE", "") in ("1", "true", "yes")


def cache_dir(kind: str) -> Path | None:
    """The folder for `kind`, made if needed; None when caching is off or the folder cannot be
    made (a read-only home: the caller builds in memory or in a temporary folder instead)."""
    if disabled():
        return None
    root = os.environ.get("GENFIT_CACHE_DIR")
    d = (Path(root) if root else Path.home() / ".cache" / "genfit") / kind
    try:
        d.mkdir(parents=True, exist_ok=True)
        return d
    except OSError:
        return None
