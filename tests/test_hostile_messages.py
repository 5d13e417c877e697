"""Hostile inputs, class 7 of issue 18: the messages themselves.

Every ``CalibkitError`` raised in ``calibkit/`` says what to do (``fix=``) unless it is knowingly
exempt; every CLI option a message names exists in ``calibkit``'s own parser (or is another
program's, named with it); every ``calibkit.x.y`` a message names exists; YAML errors are one
line naming the file; a broken ``cell.yaml`` of a real cell never suggests recreating the cell;
pinocchio / urdfdom's C++ output never precedes calibkit's own line.
"""

from __future__ import annotations

import argparse
import ast
import importlib
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from calibkit.core.errors import CalibkitError, DataError, ModelError

REPO = Path(__file__).resolve().parents[1]
PKG = REPO / "calibkit"
ERRORS = {"CalibkitError", "ModelError", "DataError", "CellError", "URScriptError",
          "CellWriteError"}
#: Folders whose errors are knowingly without a fix, and why.
EXEMPT = {
    "calibkit/sim/": "the virtual cell's own API: called by calibkit's code, never by a user",
    "calibkit/workflow/virtual/": "the virtual operator: called by calibkit's code only",
    "calibkit/viz/": "view helpers: called by the step figures with calibkit's own arrays",
}
#: Options of other programs a message may name, with the program it must name too.
FOREIGN_OPTIONS = {"--force-reinstall": "pip", "--buffered": "record.py"}
OPTION = re.compile(r"(?<![\w-])--[a-z][a-z0-9-]*")
NAME = re.compile(r"(?<![\w/.])calibkit(?:\.[A-Za-z_]\w*)+(?![\w-]*/)")  # not a schema id


def _files():
    return sorted(PKG.rglob("*.py"))


def _rel(p: Path) -> str:
    return p.relative_to(REPO).as_posix()


def _raises():
    """(file, line, call) of every ``raise <CalibkitError family>(...)`` in calibkit/."""
    for p in _files():
        for node in ast.walk(ast.parse(p.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Raise) and isinstance(node.exc, ast.Call):
                f = node.exc.func
                name = f.id if isinstance(f, ast.Name) else getattr(f, "attr", None)
                if name in ERRORS:
                    yield _rel(p), node.lineno, node.exc, name


def _message_strings():
    """(file, line, text) of every string constant in calibkit/ that is not a docstring."""
    for p in _files():
        tree = ast.parse(p.read_text(encoding="utf-8"))
        docs = {id(n.body[0].value) for n in ast.walk(tree)
                if isinstance(n, (ast.Module, ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef))
                and n.body and isinstance(n.body[0], ast.Expr)
                and isinstance(n.body[0].value, ast.Constant)}
        for n in ast.walk(tree):
            if isinstance(n, ast.Constant) and isinstance(n.value, str) and id(n) not in docs:
                yield _rel(p), n.lineno, n.value


def _has_default_fix(cls_name: str) -> bool:
    import calibkit.io.urscript as us

    cls = {"URScriptError": us.URScriptError}.get(cls_name)
    return cls is not None and bool(cls("x").fix)


def test_every_raise_says_what_to_do():
    """A raise without fix= is in an exempt folder or of a class with a default fix."""
    total, missing = 0, []
    for path, line, call, name in _raises():
        total += 1
        if any(path.startswith(d) for d in EXEMPT) or _has_default_fix(name):
            continue
        kws = {k.arg for k in call.keywords}
        if "fix" in kws or None in kws or len(call.args) >= 3:
            continue
        missing.append(f"{path}:{line} {ast.unparse(call)[:90]}")
    assert total > 700, total  # the scan sees the code base
    assert missing == [], "\n".join(missing)


def _cli_options() -> set[str]:
    from calibkit.workflow.cli import build_parser

    opts: set[str] = set()

    def walk(parser):
        for a in parser._actions:
            opts.update(a.option_strings)
            if isinstance(a, argparse._SubParsersAction):
                for sub in a.choices.values():
                    walk(sub)
    walk(build_parser())
    return opts


def test_named_options_exist():
    """`--encoding`, `--mapping` were named by fixes but the CLI lacks them."""
    opts = _cli_options()
    assert {"--urdf", "--kind", "--force", "--virtual", "--smoke"} <= opts
    bad = []
    for path, line, text in _message_strings():
        for o in OPTION.findall(text):
            if o in opts or (o in FOREIGN_OPTIONS and FOREIGN_OPTIONS[o] in text):
                continue
            bad.append(f"{path}:{line} {o} in {text[:70]!r}")
    assert bad == [], "\n".join(bad)


def _exists(dotted: str) -> bool:
    parts = dotted.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
        except ImportError:
            continue
        try:
            for a in parts[i:]:
                obj = getattr(obj, a)
        except AttributeError:
            return False
        return True
    return False


def test_named_functions_exist():
    """`calibkit.cleaning.clean` was named by a fix after it moved."""
    assert _exists("calibkit.core.cleaning.clean") and not _exists("calibkit.core.cleaning.no")
    bad = [f"{path}:{line} {m}" for path, line, text in _message_strings()
           for m in NAME.findall(text.rstrip(".")) if not _exists(m.rstrip("."))]
    assert bad == [], "\n".join(bad)


# ---- YAML errors: one line, the file named -------------------------------------------------
BAD_YAML = "name: x\njoints:\n  - {name: a\n  b: : [\n"


def _one_line(err: CalibkitError, path: Path):
    text = str(err)
    assert "\n" not in text and "<unicode string>" not in text, text
    assert str(path) in text and "line " in text and "What to do:" in text, text
    assert len(text) < 400, text


def test_yaml_mdh_table(tmp_path):
    from calibkit.core.kinematics import load_model

    p = tmp_path / "bad_mdh.yaml"
    p.write_text(BAD_YAML)
    with pytest.raises(ModelError) as e:
        load_model(str(p))
    _one_line(e.value, p)


def test_yaml_column_mapping(tmp_path):
    from calibkit.collected import read_mapping

    p = tmp_path / "mapping.yaml"
    p.write_text(BAD_YAML)
    with pytest.raises(DataError) as e:
        read_mapping(p)
    _one_line(e.value, p)


def test_yaml_intrinsics(tmp_path):
    from calibkit.io.camera import read_intrinsics

    p = tmp_path / "intrinsics.yaml"
    p.write_text(BAD_YAML)
    with pytest.raises(DataError) as e:
        read_intrinsics(p)
    _one_line(e.value, p)


def test_yaml_not_utf8(tmp_path):
    from calibkit.core.kinematics import load_model

    p = tmp_path / "latin1.yaml"
    p.write_bytes("name: Gelenk\xe4\n".encode("latin-1"))
    with pytest.raises(ModelError) as e:
        load_model(str(p))
    assert "UTF-8" in str(e.value) and str(p) in str(e.value) and "\n" not in str(e.value)


# ---- a broken cell.yaml of a real cell: never `new --virtual` / `new --force` ----------------
@pytest.mark.parametrize("argv", [["status"], ["report"], ["run", "--smoke"],
                                  ["import", "collect", "x.csv"]])
@pytest.mark.parametrize("body", ["robot: [\n", "name: x\n", "robot: {source: ur10e}\n"
                                  "virtual: {seed: abc}\n", "\xff\xfe\x00"])
def test_real_cell_broken_yaml_never_suggests_recreating(tmp_path, capsys, argv, body):
    from calibkit.cell import Cell
    from calibkit.workflow.cli import main as cli

    c = Cell.create(tmp_path / "cell", robot="ur10e")
    c.store_raw("03_collect/measurements/train.csv", b"q1,x\n0.1,2\n")
    (c.path / "cell.yaml").write_bytes(body.encode("latin-1"))
    (tmp_path / "x.csv").write_text("q1,x\n")
    cmd = [argv[0], str(c.path), *argv[1:]]
    rc = cli(cmd)
    err = capsys.readouterr().err
    assert rc == 2 and err.startswith("error: ") and "Traceback" not in err, err
    assert "--virtual" not in err and "new --force" in err and "delete" in err, err
    assert len(err.strip().splitlines()) == 1 and "<unicode string>" not in err, err
    assert (c.path / "raw/03_collect/measurements/train.csv").exists()


# ---- pinocchio / urdfdom's C++ output is not printed before calibkit's line ---------------
@pytest.mark.parametrize("cmd", ["new", "identify"])
def test_urdfdom_noise_not_printed_by_the_cli(public_datasets, tmp_path, cmd):
    text = (public_datasets / "figaroh-ur10/ur10_robot_nomesh.urdf").read_text()
    p = tmp_path / "hinge.urdf"
    p.write_text(text.replace('<joint name="elbow_joint" type="revolute">',
                              '<joint name="elbow_joint" type="hinge">'))
    args = (["new", str(tmp_path / "cell"), "--urdf", str(p), "--tool-frame", "tool0"]
            if cmd == "new" else
            ["identify", "--model", str(p), "--tool-frame", "tool0", "--data",
             str(public_datasets / "ipa-ur10/measurements_iso_cubes_D.csv")])
    r = subprocess.run([sys.executable, "-m", "calibkit", *args], capture_output=True,
                       text=True, env={**os.environ, "PYTHONPATH": str(REPO)}, timeout=120)
    assert r.returncode == 2, (r.returncode, r.stderr)
    assert r.stderr.startswith("error: ") and "hinge" in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert r.stdout.strip() == "", r.stdout
