"""FitResult: plain JSON-serialisable data (instances, parameters, std. errors, provenance); IO."""
from __future__ import annotations

import json
import os
import tempfile
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from genfit import __version__
from genfit.diagnostics import InputError


@dataclass
class Instance:
    id: str
    params: dict[str, Any]
    stderr: dict[str, Any]
    score: float
    inliers: int
    rms: float
    parts: list[dict]


@dataclass
class FitResult:
    model: dict
    cloud: dict
    objective: dict
    instances: list[Instance]
    timing: dict
    status: dict = field(default_factory=lambda: {"ok": True, "message": ""})
    settings: dict = field(default_factory=dict)
    genfit: str = __version__
    ranking: list | None = None  # model selection: every candidate, best first (see commands.RANKING_RULE)

    def to_dict(self) -> dict:
        d = asdict(self)
        order = ["genfit", "model", "cloud", "objective", "instances", "timing", "status", "settings"]
        out = {k: d[k] for k in order}
        if self.ranking is not None:
            out["ranking"] = self.ranking
        return out

    @staticmethod
    def from_dict(d: dict) -> "FitResult":
        inst = [Instance(**{k: i[k] for k in Instance.__dataclass_fields__}) for i in d["instances"]]
        return FitResult(d["model"], d["cloud"], d["objective"], inst, d.get("timing", {}),
                         d.get("status", {"ok": True, "message": ""}), d.get("settings", {}),
                         d.get("genfit", "?"), d.get("ranking"))


def _umask() -> int:
    m = os.umask(0)
    os.umask(m)
    return m


def publish(tmp: str, path: Path) -> None:
    """Give a finished temporary file the permissions a plain open() would (mkstemp makes it
    private, 0600) and move it into place in one step."""
    os.chmod(tmp, 0o666 & ~_umask())
    os.replace(tmp, path)


@contextmanager
def atomic_output(path: Path, suffix: str = ".tmp"):
    """Yield a temporary path in path's folder for a writer that wants a file name (OCCT's);
    on success it replaces `path` in one step, on failure it is removed: never a half-written file.
    The file system's refusals (no such folder, permission, a full disk) are InputErrors naming
    `path`, not the temporary file."""
    path = Path(path)
    tmp = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix, dir=path.parent)
        os.close(fd)
        yield tmp
        publish(tmp, path)
    except OSError as e:
        raise InputError(f"cannot write: {e.strerror or e}", file=str(path)) from None
    finally:
        if tmp is not None and os.path.exists(tmp):
            os.unlink(tmp)


def write_atomic(path: Path, data: bytes) -> None:
    """Write via a temporary file in the same folder and rename: never a half-written file."""
    with atomic_output(path) as tmp:
        with open(tmp, "wb") as f:
            f.write(data)


def save_result(result: FitResult, path: Path) -> None:
    write_atomic(path, (json.dumps(result.to_dict(), indent=2, allow_nan=False, default=_jsonable) + "\n").encode())


def _jsonable(o):
    import numpy as np
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(type(o).__name__)


def load_result(path: str) -> FitResult:
    try:
        d = json.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError("no such result file", file=path) from None
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise InputError(f"not a genfit result.json ({e})", file=path) from None
    try:
        return FitResult.from_dict(d)
    except (KeyError, TypeError) as e:
        raise InputError(f"result.json lacks the key {e}", file=path) from None
