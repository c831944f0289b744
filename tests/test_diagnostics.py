"""Golden diagnostics: every error kind is file:line:col: error: message, with a caret."""
import re

import pytest

from genfit.diagnostics import GenfitError, ModelError
from genfit.load import load_model

from conftest import run_cli

GOOD = """model M {
    param r : length in 1 m .. 2 m
    part c : Column = cylinder(base: vec3(0, 0, 0), axis: +z, radius: r, height: 1 m)
}
"""

CASES = [
    ("syntax", GOOD.replace("vec3(0, 0, 0),", "vec3(0, 0, 0)"), 3, r"unexpected name 'axis'; expected .*','"),
    ("reversed", GOOD.replace("1 m .. 2 m", "2 m .. 1 m"), 2, r"reversed bounds for 'r': lower 2 is above upper 1"),
    ("empty", GOOD.replace("1 m .. 2 m", "1 m .. 1 m"), 2, r"empty bounds for 'r'"),
    ("unknown name", GOOD.replace("radius: r", "radius: rr"), 3, r"unknown name 'rr'"),
    ("unit mismatch", GOOD.replace("height: 1 m", "height: 1 deg"), 3,
     r"unit mismatch: argument 'height' of 'cylinder' must be a length, not an angle"),
    ("add mismatch", GOOD.replace("radius: r", "radius: r + 3 deg"), 3, r"unit mismatch: a length \+ an angle"),
    ("wrong type", GOOD.replace("radius: r", "radius: vec2(1, 2)"), 3, r"must be a length, not a vec2"),
    ("int bound", "model M {\n    param n : int in 1.5 .. 4\n    part c = sphere(radius: n * 1 m)\n}\n", 2,
     r"bound 1.5 of integer parameter 'n' is not an integer"),
    ("bad type", GOOD.replace("length in", "lenght in"), 2, r"unknown parameter type 'lenght'.*"),
    ("unknown arg", GOOD.replace("axis: +z", "axes: +z"), 3, r"'cylinder' has no argument 'axes'"),
    ("unknown stdlib use", "use stdlib.nope\n" + GOOD, 1, r"unknown standard model 'nope'"),
    ("unclosed", GOOD.rstrip().rstrip("}"), 3, r"unexpected end of file"),
]


@pytest.mark.parametrize("name,src,line,msg", CASES, ids=[c[0] for c in CASES])
def test_model_errors_are_positioned(tmp_path, name, src, line, msg):
    f = tmp_path / "bad.gm"
    f.write_text(src)
    with pytest.raises(ModelError) as ei:
        load_model(str(f))
    text = ei.value.render()
    assert re.match(rf"{re.escape(str(f))}:{line}:\d+: error: ", text), text
    assert re.search(msg, text), text
    assert "^" in text  # the caret under the source line


def test_recursive_use(tmp_path):
    (tmp_path / "a.gm").write_text("use b\nmodel A {\n    param r : length = 1\n    part s = sphere(radius: r)\n}\n")
    (tmp_path / "b.gm").write_text("use a\nmodel B {\n    param r : length = 1\n    part s = sphere(radius: r)\n}\n")
    with pytest.raises(ModelError, match=r"recursive 'use'") as ei:
        load_model(str(tmp_path / "a.gm"))
    assert re.match(r".*b\.gm:1:1: error: recursive", ei.value.render())


def test_unknown_stdlib_name():
    with pytest.raises(GenfitError, match="unknown standard model 'nope'") as ei:
        load_model("stdlib:nope")
    assert "column_row" in ei.value.render()  # lists the known ones


def test_cli_check_exit_codes(tmp_path):
    f = tmp_path / "bad_bound.gm"
    f.write_text(GOOD.replace("1 m .. 2 m", "2 m .. 1 m"))
    r = run_cli("check", f)
    assert r.returncode == 1 and "Traceback" not in r.stderr
    assert re.search(r"bad_bound\.gm:2:\d+: error: reversed bounds", r.stderr)
    ok = tmp_path / "ok.gm"
    ok.write_text(GOOD)
    r = run_cli("check", ok)
    assert r.returncode == 0, r.stderr
    r = run_cli("check", "stdlib:nope")
    assert r.returncode == 1 and "unknown standard model" in r.stderr


def test_every_stdlib_model_checks():
    from genfit.load import stdlib_names
    names = stdlib_names()
    assert {"plane", "box", "sphere", "cylinder", "cone", "torus", "column_row", "stairway"} <= set(names)
    for n in names:
        assert load_model(f"stdlib:{n}").main.params


def test_composition_labels_parts(tmp_path):
    import numpy as np
    from genfit.compiler.lower import compile_problem
    f = tmp_path / "pair.gm"
    f.write_text("use stdlib.column_row\nmodel Pair {\n    param n : int = 3\n"
                 "    part north : Colonnade = ColumnRow(count: n, first: vec2(0, 5), last: vec2(10, 5), radius: 0.3, base: 0, height: 4)\n"
                 "    part south = ColumnRow(count: n, first: vec2(0, -5), last: vec2(10, -5), radius: 0.3, base: 0, height: 4)\n}\n")
    pb = compile_problem(load_model(str(f)))
    labels = [p["label"] for p in pb.parts(np.zeros(0))]
    assert labels == [f"{s}/column[{i}]" for s in ("north", "south") for i in range(3)]
    assert all(p["class"] == "Column" for p in pb.parts(np.zeros(0)))


def test_grammar_tables_cached_and_rebuilt_when_unreadable(tmp_path, monkeypatch, capfd):
    """The parser's LALR tables go to $GENFIT_CACHE_DIR/grammar; a damaged file is rebuilt without
    a word, and the parser from the file reports the same positioned errors."""
    from genfit.grammar import parse
    monkeypatch.setenv("GENFIT_CACHE_DIR", str(tmp_path))
    bad = tmp_path / "bad.gm"
    bad.write_text(CASES[0][1])

    def fresh_check():
        parse.parser.cache_clear()
        load_model(_write(tmp_path, GOOD))
        with pytest.raises(ModelError, match=CASES[0][3]) as e:
            load_model(str(bad))
        return str(e.value)
    try:
        built = fresh_check()
        (cached,) = (tmp_path / "grammar").iterdir()
        assert cached.stat().st_size > 1000
        assert fresh_check() == built  # loaded from the file
        cached.write_bytes(b"not a lark cache\n\x00\x01")
        assert fresh_check() == built  # rebuilt
        assert cached.read_bytes()[:16] != b"not a lark cache"
        assert ":3:" in built and capfd.readouterr().err == ""
        monkeypatch.setenv("GENFIT_NO_CACHE", "1")
        cached.unlink()
        assert fresh_check() == built and not cached.exists()
    finally:
        parse.parser.cache_clear()


def _write(d, src):
    p = d / "good.gm"
    p.write_text(src)
    return str(p)
