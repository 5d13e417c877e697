"""``calibkit course new``: one sealed virtual cell per trainee and the trainer's key.

Layout::

    COURSE/
      trainees/<name>/     one virtual cell per trainee (hand these out)
      trainer/course.key   the course key (seals the trainees' seeds and faults)
      trainer/key.json     the answer key: each trainee's seed, faults and their sizes
      README.txt

A trainee cell's ``cell.yaml`` holds ``virtual: {sealed: "ck1.…"}`` (:mod:`calibkit.workflow.course.key`):
no seed, no scenario name, nothing of the truth. The trainer keeps ``trainer/`` away from the
trainees (or moves it and sets ``$CALIBKIT_COURSE_KEY`` to the key file where the trainees'
notebooks run: the virtual producers need the key to generate the measurements).
"""

from __future__ import annotations

import datetime as _dt
import os
from pathlib import Path
from typing import Iterable, Mapping

import numpy as np
import yaml

from calibkit.core.errors import CellError, DataError

__all__ = ["COUNTS", "DEFAULT_POOL", "parse_faults", "draw_faults", "describe_fault",
           "new_course", "load_key"]

#: Fault counts a course can give a trainee.
COUNTS = {"none": 0, "one": 1, "two": 2, "0": 0, "1": 1, "2": 2}
#: Scenarios a course draws from by default (``motor_swap_j3`` is ``wrong_zero`` at one size;
#: ``cold_robot`` is left out: in the notebooks' flow the 02 virtual operator records its own
#: warm-up run from cold, so the trainee's 02 verdict is "warm" and nothing shows the fault).
DEFAULT_POOL = ("wrong_zero", "bad_tcp", "wrong_payload", "handeye_no_rotation",
                "tracker_bumped", "loose_target", "validation_leak",
                "collision")
KEY_JSON = Path("trainer") / "key.json"


def parse_faults(spec: str | Iterable[str] | None) -> tuple[list[int], list[str]]:
    """``--faults`` → (fault counts allowed, scenario pool).

    Count words (``none``, ``one``, ``two``) give the counts (default all three); scenario
    names give the pool (default :data:`DEFAULT_POOL`). ``--faults bad_tcp`` alone: every
    trainee gets that one fault (at a drawn size).
    """
    from calibkit.workflow.scenarios import SCENARIOS

    items = [t.strip() for t in (spec.split(",") if isinstance(spec, str) else spec or ())
             if t and t.strip()]
    counts = sorted({COUNTS[t] for t in items if t in COUNTS})
    pool = [t for t in items if t not in COUNTS]
    bad = [t for t in pool if t not in SCENARIOS]
    if bad:
        raise DataError(f"--faults names unknown scenarios {bad}.", where="--faults",
                        fix="give none, one, two and/or scenario names: "
                            + ", ".join(SCENARIOS) + " (docs/training.md).")
    if not counts:
        counts = [1] if len(pool) == 1 else [0, 1, 2]
    pool = pool or list(DEFAULT_POOL)
    if max(counts) > len(pool):
        raise DataError(f"Two faults per trainee need at least two scenarios (pool {pool}).",
                        where="--faults", fix="add scenario names, or allow none,one only.")
    return counts, pool


def describe_fault(name: str, size: Mapping | None = None) -> str:
    """One line for the trainer: the fault and its size."""
    size = dict(size or {})
    if name in ("wrong_zero",) and size:
        return (f"{name}: joint {size['joint'] + 1} zero off by {size['shift_deg']:+.3f}°")
    if name == "bad_tcp" and size:
        off = np.asarray(size["offset_mm"])
        return f"{name}: declared TCP off by {np.round(off, 1).tolist()} mm ({np.linalg.norm(off):.1f} mm)"
    if name == "wrong_payload" and size:
        return (f"{name}: declared mass off by {size['mass_error_kg']:+.1f} kg, CoM by "
                f"{np.linalg.norm(size['com_error_mm']):.0f} mm")
    if name == "collision" and size:
        return f"{name}: joint {size['joint'] + 1} shifted {size['shift_deg']:+.3f}° after calibration"
    if name == "validation_leak" and size:
        return f"{name}: {size['n_poses']} hold-out poses in the fitting file"
    if name == "loose_target" and size:
        return f"{name}: SMR slipped {np.linalg.norm(size['slip_mm']):.2f} mm on the tool"
    if name == "tracker_bumped" and size:
        return f"{name}: tracker moved {np.linalg.norm(size['bump_mm']):.2f} mm mid-session"
    return name


def draw_faults(rng: np.random.Generator, n_faults: int, pool: list[str]) -> list[dict]:
    """``n_faults`` different faults from ``pool`` (different causes), each with a drawn size."""
    from calibkit.workflow.scenarios import SCENARIOS, draw_params

    order = list(rng.permutation(pool))
    out, causes = [], set()
    for name in order:
        sc = SCENARIOS[name]
        if len(out) == n_faults:
            break
        if sc.cause in causes:
            continue
        size = draw_params(name, rng)
        out.append({"name": name, "size": size, "step": sc.step, "cause": sc.cause,
                    "description": describe_fault(name, size)})
        causes.add(sc.cause)
    return out


def new_course(course: str | os.PathLike, trainees: int | list[str], faults=None,
               seed: int | None = None, robot: str = "ur10e", force: bool = False,
               robot_seeds: list[int] | None = None) -> dict:
    """Create a course: a sealed virtual cell per trainee, the course key and the answer key.

    Parameters
    ----------
    course : path-like
        The course folder (created).
    trainees : int or list of str
        How many trainees (named ``trainee_01`` …), or their names (folder names).
    faults : str or list of str, optional
        See :func:`parse_faults`. The counts are dealt in turn over a shuffled class, so a
        class of 3 with ``none,one,two`` has one cell of each.
    seed : int, optional
        Seed of the draw (robots, faults, sizes); default random (recorded in the key).
    robot : str
        Built-in robot of every cell.
    force : bool
        Replace an existing course folder's trainee cells and keys.
    robot_seeds : list of int, optional
        The trainees' robots (virtual cell seeds, one per trainee, e.g. robots the trainer has
        run through once); default drawn (:func:`~calibkit.workflow.virtual.truth.usable_seed`).

    Returns
    -------
    dict
        The answer key (as written to ``COURSE/trainer/key.json``).
    """
    from calibkit.cell import Cell, atomic_write_bytes, atomic_write_json
    from calibkit.workflow.course.key import KEY_FILE, new_key, seal, write_key

    course = Path(course)
    names = ([f"trainee_{i + 1:02d}" for i in range(int(trainees))]
             if isinstance(trainees, int) else [str(n) for n in trainees])
    if not names or len(set(names)) != len(names) or any(
            not n or "/" in n or n.startswith(".") for n in names):
        raise DataError(f"Trainee names {names} must be one or more distinct folder names.",
                        where="--trainees", fix="give a count (--trainees 6) or distinct names.")
    if (course / KEY_FILE).exists() and not force:
        raise CellError("A course already exists here (its key would be replaced and its "
                        "trainee cells could no longer be opened).", where=str(course),
                        fix="choose another folder, or add --force to start the course again.")
    counts, pool = parse_faults(faults)
    seed = int(np.random.SeedSequence().entropy % 2**31) if seed is None else int(seed)
    rng = np.random.default_rng([seed, 2020])
    from calibkit.workflow.virtual.truth import usable_seed

    if robot_seeds is not None:
        robot_seeds = [int(x) for x in robot_seeds]
        if len(robot_seeds) != len(names) or len(set(robot_seeds)) != len(names):
            raise DataError(f"{len(robot_seeds)} robot seeds for {len(names)} trainees.",
                            where="--robot-seeds", fix="give one distinct seed per trainee.")
    robot_seeds = list(robot_seeds or [])
    while len(robot_seeds) < len(names):  # a tracker placed within reach (see usable_seed)
        s = int(rng.integers(100, 100000))
        if s not in robot_seeds and usable_seed(robot, s):
            robot_seeds.append(s)
    dealt = [counts[i % len(counts)] for i in range(len(names))]
    dealt = [int(x) for x in rng.permutation(dealt)]
    key = new_key()
    entries = []
    for name, rseed, n in zip(names, robot_seeds, dealt):
        fs = draw_faults(rng, n, pool)
        cell = Cell.create(course / "trainees" / name, robot=robot, virtual_seed=int(rseed),
                           name=name, overwrite=force)
        token = seal(key, {"seed": int(rseed), "faults": [
            {"name": f["name"], "size": f["size"]} for f in fs], "trainee": name})
        config = dict(cell.config)
        config["virtual"] = {"sealed": token}
        atomic_write_bytes(cell.path / "cell.yaml",
                           yaml.safe_dump(config, sort_keys=False, allow_unicode=True).encode())
        entries.append({"name": name, "cell": f"trainees/{name}", "robot_seed": int(rseed),
                        "faults": fs})
    write_key(course, key)
    answer = {"schema": "calibkit.workflow.course/1", "course": course.name, "seed": seed,
              "robot": robot, "faults": {"counts": counts, "pool": pool},
              "created": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
              "trainees": entries}
    atomic_write_json(course / KEY_JSON, answer)
    os.chmod(course / KEY_JSON, 0o600)
    atomic_write_bytes(course / "README.txt", (
        f"calibkit training course {course.name}: {len(names)} trainee cells in trainees/.\n"
        "trainer/ holds the course key and the answer key: keep it away from the trainees.\n"
        "The trainees' notebooks need the key to generate the virtual measurements: either\n"
        "they run on this course folder, or set CALIBKIT_COURSE_KEY=/path/to/course.key in\n"
        "their environment. Grade with `calibkit course grade COURSE` (docs/training.md).\n"
    ).encode())
    return answer


def load_key(course: str | os.PathLike) -> dict:
    """The answer key of a course (``COURSE/trainer/key.json``)."""
    import json

    p = Path(course) / KEY_JSON
    if not p.is_file():
        raise CellError("Not a course folder (no trainer/key.json).", where=str(course),
                        fix="create one with `calibkit course new COURSE --trainees N`.")
    return json.loads(p.read_text(encoding="utf-8"))
