"""The CAD export worker (genfit.export.worker): the files it writes are the files genfit writes in
its own process; when it cannot do the job the caller is told (None) and nothing half-written stays."""
from __future__ import annotations

import re
import time

import pytest

from genfit.export.worker import Prepared
from genfit.result import FitResult, Instance


def _result(kind="cylinder"):
    parts = [{"label": f"ColumnRow_0/column[{i}]", "class": "Column",
              "primitive": {"type": kind, "base": [2.0 * i, -1.0, 0.0], "axis": [0.0, 0.0, 1.0], "radius": 0.3,
                            "height": 4.0, "caps": False}} for i in range(3)]
    inst = Instance("ColumnRow_0", {"count": 3, "radius": 0.3}, {"count": 0, "radius": 1e-4}, 10.0, 900, 0.005, parts)
    return FitResult({"name": "ColumnRow", "source": "stdlib:column_row"}, {"sha256": "ab" * 32, "points": 1000},
                     {}, [inst], {}, settings={"plane_size": 2.0})


def _body(path):
    """The STEP text but its time stamp and the ids of assembly links (OCCT counts those on over
    the files one process writes)."""
    return [re.sub(r"NEXT_ASSEMBLY_USAGE_OCCURRENCE\('\d+'", "NAUO(", ln) for ln in path.read_text().splitlines()
            if not ln.startswith("FILE_NAME")]


def test_worker_writes_the_same_step_and_gltf_as_the_process(tmp_path, monkeypatch):
    monkeypatch.setenv("GENFIT_EXPORT_WORKER", "1")
    from genfit.export.gltf import write_gltf
    from genfit.export.step import read_step, write_step
    res = _result()
    with Prepared(["step", "gltf", "jsonld"]).start() as prep:
        assert prep.formats == ["step", "gltf"] and prep.proc is not None
        got = prep.export(res, tmp_path / "w", 2.0)
    assert got == {"step": tmp_path / "w" / "model.step", "gltf": tmp_path / "w" / "model.glb"}
    write_step(res, tmp_path / "p" / "model.step", 2.0)
    write_gltf(res, tmp_path / "p" / "model.glb", 2.0)
    assert _body(got["step"]) == _body(tmp_path / "p" / "model.step")
    assert got["gltf"].read_bytes() == (tmp_path / "p" / "model.glb").read_bytes()
    names = {i["name"] for i in read_step(got["step"])}
    assert {"ColumnRow_fit", "ColumnRow_0", "ColumnRow_0/column[2]"} <= names
    assert sorted(p.name for p in (tmp_path / "w").iterdir()) == ["model.glb", "model.step"]  # no temporaries


def test_a_failing_export_is_handed_back_and_leaves_no_file(tmp_path, monkeypatch):
    monkeypatch.setenv("GENFIT_EXPORT_WORKER", "1")
    with Prepared(["step"]).start() as prep:
        assert prep.export(_result(kind="blob"), tmp_path / "w", 2.0) is None  # an exporter raised in the worker
        assert prep.proc is None
    assert not (tmp_path / "w").exists() or not any((tmp_path / "w").iterdir())


def test_switched_off_or_nothing_to_do_starts_no_worker(tmp_path, monkeypatch):
    monkeypatch.setenv("GENFIT_EXPORT_WORKER", "0")
    prep = Prepared(["step"]).start()
    assert prep.proc is None and prep.export(_result(), tmp_path, 2.0) is None
    monkeypatch.setenv("GENFIT_EXPORT_WORKER", "1")
    prep = Prepared(["deviation", "html"]).start()
    assert prep.formats == [] and prep.proc is None


def test_a_fit_that_fails_does_not_wait_for_the_worker(monkeypatch):
    monkeypatch.setenv("GENFIT_EXPORT_WORKER", "1")
    t = time.perf_counter()
    with pytest.raises(RuntimeError):
        with Prepared(["step"]).start() as prep:
            proc = prep.proc
            raise RuntimeError("the fit failed")
    assert time.perf_counter() - t < 2.0  # killed, not left to finish importing build123d
    assert proc.poll() is not None
