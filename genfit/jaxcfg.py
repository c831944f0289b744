"""JAX set-up shared by the compiler: float64 on the CPU (scans carry georeferenced magnitudes),
and a persistent cache of compiled XLA programs, so a model structure fitted once compiles in
milliseconds the next time (~1-3 s per distinct shape otherwise).

The cache lives in $GENFIT_CACHE_DIR, default ~/.cache/genfit/xla; GENFIT_NO_CACHE=1 (the CLI's
`--no-cache`) bypasses it. JAX keys entries by program, shapes, jax version and flags.
"""
import os
from pathlib import Path

from genfit.startup import defer_f2py  # noqa: E402

defer_f2py()
os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=true")
import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp  # noqa: E402,F401

CACHE_DIR = Path(os.environ.get("GENFIT_CACHE_DIR") or Path.home() / ".cache" / "genfit" / "xla")
if os.environ.get("GENFIT_NO_CACHE", "") not in ("1", "true", "yes"):
    try:
        CACHE_DIR.mkdir(parents=True, exist_ok=True)
        jax.config.update("jax_compilation_cache_dir", str(CACHE_DIR))
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
        jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    except OSError:  # a read-only home: fit without the cache
        pass
