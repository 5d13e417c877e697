"""Checks of a URDF's tree before pinocchio parses it, and a quiet parse.

pinocchio / urdfdom crash (signal 11) on a URDF whose joints form a loop, fail with a numpy
``LinAlgError`` on a zero joint axis, accept a 65.9 m origin (a length in mm), and print their
own C++ diagnostics on stderr before calibkit's message. :func:`check_urdf_tree` reads the XML
with the standard library first and raises a :class:`~calibkit.core.errors.ModelError` naming the
joint or link; :func:`quiet_stderr` captures file descriptor 2 around the C++ parse.
"""

from __future__ import annotations

import contextlib
import os
import sys
import tempfile
import xml.etree.ElementTree as ET

import numpy as np

from calibkit.core.errors import ModelError

MAX_LENGTH_M = 20.0  # as for MDH tables: a longer origin is a length in mm
_MOVING = ("revolute", "continuous", "prismatic", "planar")
_FIX = "Correct the URDF (check_urdf from urdfdom lists its tree)."


def _floats(text, n, what, where):
    try:
        v = np.array([float(x) for x in (text or "").split()], float)
    except ValueError:
        raise ModelError(f"{what} {text!r} is not {n} numbers.", where=where, fix=_FIX) from None
    if v.size != n or not np.isfinite(v).all():
        raise ModelError(f"{what} {text!r} is not {n} finite numbers.", where=where, fix=_FIX)
    return v


def check_urdf_tree(text: str, where: str) -> None:
    """Check that a URDF is one tree of links with sane joints, before any C++ sees it.

    Parameters
    ----------
    text : str
        The URDF XML.
    where : str
        File name for messages.

    Raises
    ------
    ModelError
        Not XML / no ``<robot>``; a joint without parent or child, or naming a link that does
        not exist; a link with two parent joints; a loop; several root links; a moving joint
        with a zero or non-finite axis; an origin not finite or beyond :data:`MAX_LENGTH_M`.
    """
    try:
        root = ET.fromstring(text)
    except ET.ParseError as e:
        raise ModelError(f"The URDF is not well-formed XML ({e}).", where=where, fix=_FIX) from None
    if root.tag != "robot":
        raise ModelError(f"The URDF's root element is <{root.tag}>, not <robot>.", where=where,
                         fix=_FIX)
    links = [ln.get("name") for ln in root.findall("link")]
    dup = sorted({n for n in links if links.count(n) > 1})
    if dup:
        raise ModelError(f"Links {dup} are defined more than once.", where=where, fix=_FIX)
    known = set(links)
    parent_of: dict[str, tuple[str, str]] = {}  # child link -> (parent link, joint)
    for j in root.findall("joint"):
        name = j.get("name")
        at = f"{where}, joint {name!r}"
        p, c = j.find("parent"), j.find("child")
        if p is None or c is None or not p.get("link") or not c.get("link"):
            raise ModelError("The joint has no <parent link=...> or <child link=...>.", where=at,
                             fix=_FIX)
        pl, cl = p.get("link"), c.get("link")
        for role, ln in (("parent", pl), ("child", cl)):
            if ln not in known:
                raise ModelError(f"The joint's {role} link {ln!r} is not defined.", where=at,
                                 fix=_FIX)
        if cl in parent_of:
            raise ModelError(f"Link {cl!r} has two parent joints ({parent_of[cl][1]!r} and "
                             f"{name!r}): the joints form a loop or a graph, not a tree; "
                             "calibkit (and URDF) model serial trees only.", where=at,
                             fix="Remove one of the two joints (model a closed chain as a tree).")
        parent_of[cl] = (pl, name)
        origin = j.find("origin")
        if origin is not None:
            xyz = _floats(origin.get("xyz", "0 0 0"), 3, "origin xyz", at)
            _floats(origin.get("rpy", "0 0 0"), 3, "origin rpy", at)
            if np.abs(xyz).max() > MAX_LENGTH_M:
                raise ModelError(f"origin xyz {xyz.tolist()} is implausibly far (> "
                                 f"{MAX_LENGTH_M:g} m); it looks like millimetres.", where=at,
                                 fix="Write URDF lengths in metres.")
        if j.get("type") in _MOVING:
            ax = j.find("axis")
            if ax is not None:
                v = _floats(ax.get("xyz", "1 0 0"), 3, "axis xyz", at)
                if np.linalg.norm(v) < 1e-9:
                    raise ModelError(f"The {j.get('type')} joint's axis is {ax.get('xyz')!r}: "
                                     "a zero vector has no direction.", where=at,
                                     fix="Give the axis as a unit vector, e.g. '0 0 1'.")
    for start in parent_of:  # a loop: following the parents comes back
        seen, ln = {start}, start
        while ln in parent_of:
            ln = parent_of[ln][0]
            if ln in seen:
                raise ModelError(f"The joints form a loop through link {ln!r}.",
                                 where=f"{where}, joint {parent_of[ln][1]!r}",
                                 fix="Remove the joint that closes the loop.")
            seen.add(ln)
    roots = [ln for ln in links if ln not in parent_of]
    if len(roots) > 1:
        raise ModelError(f"The URDF has {len(roots)} root links {roots[:6]}: its links are not "
                         "connected into one tree.", where=where,
                         fix="Connect each root link to the robot with a joint (fixed if rigid).")


@contextlib.contextmanager
def quiet_stderr(captured: list):
    """Capture file descriptor 2 (C++ output of pinocchio/urdfdom) into ``captured``."""
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError):  # no real fd 2 (some notebook front ends)
        yield
        return
    with tempfile.TemporaryFile(mode="w+b") as tmp:
        os.dup2(tmp.fileno(), 2)
        try:
            yield
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            captured.append(tmp.read().decode("utf-8", "replace").strip())
