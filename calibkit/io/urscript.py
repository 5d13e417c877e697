"""URScript export of a pose plan, and a parser of the URScript subset it emits.

The program visits the joint targets in plan order with a **unidirectional approach**: before
each target the arm goes to a pre-position ``approach_offset`` below the target on *every*
joint, then moves up to the target, so each joint's gear backlash is always taken up in the
same direction and becomes a constant (identifiable) offset. At the target it waits a
constant settle time (``sleep``) for the arm to settle and the instrument to measure, and logs
the pose index (``textmsg``) so the robot log can be matched to the tracker log. The virtual
cell's :meth:`~calibkit.sim.VirtualCell.measure_poses` approaches the same way.

Emitted subset (what :func:`parse` accepts)::

    program   := "def" NAME "(" ")" ":" NEWLINE statement* "end" NEWLINE*
    statement := "movej(" list ("," NAME "=" number)* ")"
               | "sleep(" number ")"
               | "textmsg(" string ")"
               | "#" comment
    list      := "[" number ("," number)* "]"

Joint values are in radians, in the controller's joint order (base, shoulder, elbow, wrist 1,
wrist 2, wrist 3), ``a`` in rad/s², ``v`` in rad/s.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from calibkit.core.errors import CalibkitError, DataError

__all__ = ["plan_program", "write", "parse", "Program", "Statement", "URScriptError",
           "targets", "moves"]


class URScriptError(DataError):
    """A URScript text is not in the subset calibkit emits (or is malformed).

    Without ``fix``, the message says what to do about such a programme: write it again with
    calibkit (the programme was edited by hand, or is not one of calibkit's).
    """

    def __init__(self, what: str, where: str | None = None, fix: str | None = None):
        super().__init__(what, where, fix or "write the programme again with calibkit (the "
                         "step's notebook or `calibkit run`); a hand-edited programme must keep "
                         "to the subset calibkit emits (docs/formats/03_collect.md).")


def _num(v: float) -> str:
    return f"{float(v):.8f}".rstrip("0").rstrip(".") if v != 0 else "0.0"


def _jlist(q) -> str:
    return "[" + ", ".join(_num(v) for v in q) + "]"


def plan_program(q, lower=None, upper=None, approach_offset: float = 0.01,
                 settle_s: float = 2.0, speed: float = 0.5, acceleration: float = 1.0,
                 approach_speed: float = 0.1, approach_acceleration: float = 0.5,
                 name: str = "calibkit_plan", title: str = "") -> str:
    """URScript program that visits joint targets in order, approaching each from below.

    Parameters
    ----------
    q : (N, 6) array_like
        Joint targets, rad, in plan order.
    lower, upper : (6,) array_like, optional
        Joint limits, rad: a pre-position must not leave them.
    approach_offset : float
        How far below the target every joint starts its final move, rad (> 0).
    settle_s : float
        Constant settle (and measure) time at each target, s.
    speed, acceleration : float
        Joint speed (rad/s) and acceleration (rad/s²) of the moves to the pre-positions.
    approach_speed, approach_acceleration : float
        The same for the short final approach.
    name : str
        Program (function) name: letters, digits and underscores.
    title : str
        A comment line at the top (robot, plan, date...).

    Returns
    -------
    str
        The program text (ends with a newline).

    Raises
    ------
    CalibkitError
        Bad shape, non-finite values, a non-positive offset/time, or a pre-position outside
        the joint limits (plan with a joint-limit margin ≥ the approach offset).
    """
    q = np.asarray(q, float)
    if q.ndim != 2 or q.shape[1] != 6:
        raise CalibkitError(f"URScript needs (N, 6) joint targets, got shape {q.shape}.",
                            where="plan_program",
                            fix="URScript drives 6-joint UR arms; export other robots as CSV.")
    if not np.all(np.isfinite(q)):
        bad = np.flatnonzero(~np.isfinite(q).all(axis=1))
        raise CalibkitError(f"Joint targets are not finite (poses {bad[:10].tolist()}).",
                            where="plan_program",
                            fix="check the plan: every joint target must be a finite value in rad.")
    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", name):
        raise CalibkitError(f"Program name {name!r} is not a URScript identifier.",
                            where="plan_program", fix="Use letters, digits and underscores.")
    for label, v in (("approach_offset", approach_offset), ("speed", speed),
                     ("acceleration", acceleration), ("approach_speed", approach_speed),
                     ("approach_acceleration", approach_acceleration)):
        if not (np.isfinite(v) and v > 0):
            raise CalibkitError(f"{label} must be positive, got {v}.", where="plan_program",
                                fix="give a positive value.")
    if not (np.isfinite(settle_s) and settle_s >= 0):
        raise CalibkitError(f"settle_s must be >= 0 s, got {settle_s}.", where="plan_program",
                            fix="give settle_s in seconds (>= 0).")
    pre = q - approach_offset
    if lower is not None:
        lo = np.asarray(lower, float)
        bad = np.argwhere(pre < lo - 1e-12)
        if bad.size:
            i, j = bad[0]
            raise CalibkitError(
                f"Pose {i}: joint {j + 1}'s pre-position {pre[i, j]:.4f} rad is below its lower "
                f"limit {lo[j]:.4f} rad, so it cannot be approached from below.",
                where=f"pose {i}", fix="Plan with a joint-limit margin >= the approach offset.")
    if upper is not None:
        hi = np.asarray(upper, float)
        bad = np.argwhere(q > hi + 1e-12)
        if bad.size:
            i, j = bad[0]
            raise CalibkitError(f"Pose {i}: joint {j + 1} target {q[i, j]:.4f} rad is above its "
                                f"upper limit {hi[j]:.4f} rad.", where=f"pose {i}",
                                fix=("plan the poses inside the joint limits (or correct the "
                                     "model's limits)."))
    N = len(q)
    out = [f"def {name}():"]
    if title:
        out.append(f"  # {title.replace(chr(10), ' ')}")
    out += [f"  # {N} joint targets (rad), unidirectional approach: every joint "
            f"{_num(approach_offset)} rad below the target first; settle {_num(settle_s)} s",
            f'  textmsg("{name}: start, {N} poses")']
    for i, (p, t) in enumerate(zip(pre, q)):
        out += [f"  # pose {i}",
                f"  movej({_jlist(p)}, a={_num(acceleration)}, v={_num(speed)})",
                f"  movej({_jlist(t)}, a={_num(approach_acceleration)}, v={_num(approach_speed)})",
                f"  sleep({_num(settle_s)})",
                f'  textmsg("{name}: pose {i} of {N} reached")']
    out += [f'  textmsg("{name}: done")', "end", ""]
    return "\n".join(out)


def write(path, text: str) -> Path:
    """Write a program after checking it parses (atomic), returns the path."""
    parse(text)
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    tmp.replace(path)
    return path


# ---------------------------------------------------------------------- parser
@dataclass
class Statement:
    """One statement: ``kind`` is ``movej``, ``sleep``, ``textmsg`` or ``comment``."""

    kind: str
    args: list
    kwargs: dict = field(default_factory=dict)
    line: int = 0


@dataclass
class Program:
    """A parsed program: its name and its statements in order."""

    name: str
    statements: list


_TOKEN = re.compile(r"""
    (?P<ws>[ \t]+)
  | (?P<number>[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?)
  | (?P<name>[A-Za-z_][A-Za-z0-9_]*)
  | (?P<string>"[^"\\\n]*")
  | (?P<punct>[()\[\],=:])
""", re.VERBOSE)

_MOVEJ_KW = {"a", "v", "t", "r"}


def _tokens(text: str, lineno: int):
    pos, out = 0, []
    while pos < len(text):
        m = _TOKEN.match(text, pos)
        if not m:
            raise URScriptError(f"Unexpected character {text[pos]!r}.",
                                where=f"line {lineno}, column {pos + 1}")
        if m.lastgroup != "ws":
            out.append((m.lastgroup, m.group()))
        pos = m.end()
    return out


class _Cursor:
    def __init__(self, toks, lineno):
        self.toks, self.i, self.lineno = toks, 0, lineno

    def peek(self):
        return self.toks[self.i] if self.i < len(self.toks) else (None, None)

    def take(self, kind=None, value=None):
        tok = self.peek()
        if tok[0] is None or (kind and tok[0] != kind) or (value and tok[1] != value):
            want = value or kind
            raise URScriptError(f"Expected {want!r}, found {tok[1]!r}.",
                                where=f"line {self.lineno}")
        self.i += 1
        return tok[1]

    def number(self):
        v = float(self.take("number"))
        if not math.isfinite(v):
            raise URScriptError("Number is not finite.", where=f"line {self.lineno}")
        return v

    def end(self):
        if self.i != len(self.toks):
            raise URScriptError(f"Unexpected {self.toks[self.i][1]!r} after the statement.",
                                where=f"line {self.lineno}")


def _statement(line: str, lineno: int) -> Statement:
    c = _Cursor(_tokens(line, lineno), lineno)
    fn = c.take("name")
    c.take("punct", "(")
    if fn == "movej":
        c.take("punct", "[")
        vals = [c.number()]
        while c.peek() == ("punct", ","):
            c.take()
            vals.append(c.number())
        c.take("punct", "]")
        kw = {}
        while c.peek() == ("punct", ","):
            c.take()
            key = c.take("name")
            if key not in _MOVEJ_KW or key in kw:
                raise URScriptError(f"movej has no (or a repeated) argument {key!r}.",
                                    where=f"line {lineno}")
            c.take("punct", "=")
            kw[key] = c.number()
        c.take("punct", ")")
        c.end()
        if len(vals) != 6:
            raise URScriptError(f"movej needs 6 joint values, got {len(vals)}.",
                                where=f"line {lineno}")
        return Statement("movej", vals, kw, lineno)
    if fn == "sleep":
        v = c.number()
        c.take("punct", ")")
        c.end()
        if v < 0:
            raise URScriptError("sleep time is negative.", where=f"line {lineno}")
        return Statement("sleep", [v], {}, lineno)
    if fn == "textmsg":
        s = c.take("string")
        c.take("punct", ")")
        c.end()
        return Statement("textmsg", [s[1:-1]], {}, lineno)
    raise URScriptError(f"Function {fn!r} is not in the emitted subset.", where=f"line {lineno}")


def parse(text: str) -> Program:
    """Parse a program of the subset :func:`plan_program` emits.

    Parameters
    ----------
    text : str

    Returns
    -------
    Program

    Raises
    ------
    URScriptError
        With the line number of the first problem.
    """
    lines = text.split("\n")
    k = 0
    while k < len(lines) and not lines[k].strip():
        k += 1
    if k == len(lines):
        raise URScriptError("Empty program.", where="line 1")
    head = re.fullmatch(r"def\s+([A-Za-z_][A-Za-z0-9_]*)\s*\(\s*\)\s*:\s*", lines[k])
    if not head:
        raise URScriptError("A program starts with 'def <name>():'.", where=f"line {k + 1}")
    name, stmts, closed = head.group(1), [], False
    for i in range(k + 1, len(lines)):
        raw, lineno = lines[i], i + 1
        s = raw.strip()
        if closed:
            if s:
                raise URScriptError("Text after 'end'.", where=f"line {lineno}")
            continue
        if not s:
            continue
        if s == "end":
            if raw != "end":
                raise URScriptError("'end' of the program must start the line.",
                                    where=f"line {lineno}")
            closed = True
            continue
        if not raw.startswith((" ", "\t")):
            raise URScriptError("Statements inside def must be indented.", where=f"line {lineno}")
        if s.startswith("#"):
            stmts.append(Statement("comment", [s[1:].strip()], {}, lineno))
            continue
        if s.startswith(("def ", "end")) or s in ("def",):
            raise URScriptError(f"Nested or stray {s.split()[0]!r}.", where=f"line {lineno}")
        stmts.append(_statement(s, lineno))
    if not closed:
        raise URScriptError(f"'def {name}()' has no matching 'end'.", where=f"line {len(lines)}")
    return Program(name, stmts)


def moves(program: Program) -> np.ndarray:
    """Every ``movej`` target in order, (M, 6) rad."""
    return np.array([s.args for s in program.statements if s.kind == "movej"]).reshape(-1, 6)


def targets(program: Program) -> np.ndarray:
    """The measurement targets: each ``movej`` directly followed by a ``sleep``, (N, 6) rad."""
    st = [s for s in program.statements if s.kind != "comment"]
    out = [a.args for a, b in zip(st, st[1:]) if a.kind == "movej" and b.kind == "sleep"]
    return np.array(out).reshape(-1, 6)
