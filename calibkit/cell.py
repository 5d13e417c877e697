"""The cell folder: the only state shared between the notebooks.

Layout of a cell folder ``CELL/``::

    cell.yaml                  configuration (robot model spec, instruments, tolerances)
    config/                    model files (URDF / MDH table) copied in: the cell is self-contained
    raw/                       raw data exactly as received, read-only, listed in raw/index.json
    steps/<step>/result.json   one result per step, with provenance
    steps/<step>/arrays.<h>.npz  optional arrays of that result (``<h>``: 12 hex of its sha256)
    report/report.pdf          the signed-off report (``calibkit report CELL``)

Every file calibkit writes here is written atomically (temporary file in the same folder, fsync,
``os.replace``): a killed process leaves either the previous file or the new one, never half of
one. A result's arrays go to a content-named file written *before* result.json, and result.json
names that file and its sha256, so the previous result stays readable until the new json lands.

A step's result is *stale* when something it was computed from has changed since: an upstream
result (compared by the sha256 of its result.json recorded in provenance), a raw input file, or
the cell's robot model; staleness is transitive (re-mastering invalidates the identification and
everything that used it).
"""

from __future__ import annotations

import io
import json
import os
import re
import shutil
from pathlib import Path, PurePosixPath
from typing import Any, Iterable, Mapping

import numpy as np
import yaml

from calibkit import seal
from calibkit.core.atomic import CellWriteError, atomic_write_bytes, sha256_file  # noqa: F401 (re-exported)
from calibkit.core.errors import CellError, yaml_problem

from calibkit.procedure import (DEFAULT_INSTRUMENTS, DEFAULT_TOLERANCES,  # noqa: F401 (re-exported)
                                PREREQUISITES, STEP_TITLES, STEPS, TOOL_KEYS, Prerequisites,
                                notebook_for)
from calibkit.records import (CELL_SCHEMA, RAW_INDEX_SCHEMA, SCHEMA, Result,  # noqa: F401
                              StepStatus, _now, _version, atomic_write_json, sha256_bytes,
                              to_jsonable)


def _check_step(step: str) -> None:
    if step not in PREREQUISITES:
        raise CellError(f"Unknown step {step!r}.", fix=f"use one of {', '.join(STEPS)}.")


def _check_raw_name(name: str) -> str:
    p = PurePosixPath(name)
    if (not name or "\\" in name or p.is_absolute() or any(s in ("", ".", "..") or s.startswith(".")
                                                          for s in name.split("/"))
            or name == "index.json"):
        raise CellError(f"Invalid raw file name {name!r}.",
                        fix="use a relative name like 'tracker/run1.csv' "
                            "(no '..', no leading dots).")
    return name


def _is_partial_cell(path: Path) -> bool:
    """What an interrupted :meth:`Cell.create` leaves: no cell.yaml, its three folders, nothing
    in raw/ and steps/, only the model copy in config/ (and temporary files)."""
    if (path / "cell.yaml").exists() or not (path / "config").is_dir():
        return False
    names = {p.name for p in path.iterdir() if not (p.name.startswith(".cell.yaml.")
                                                     and p.name.endswith(".tmp"))}
    if not names <= {"config", "raw", "steps"}:
        return False
    return not any(p.is_file() for sub in ("raw", "steps") for p in (path / sub).rglob("*")) and \
        len([p for p in (path / "config").iterdir()]) <= 2


class Cell:
    """A cell folder. Create one with :meth:`Cell.create`, open one with :meth:`Cell.open`."""

    def __init__(self, path: Path, config: dict):
        self.path = Path(path)
        self.config = config

    # ---- creating and opening -------------------------------------------------------------
    @classmethod
    def create(cls, path: str | os.PathLike, robot: str | None = None, model_file=None,
               base_frame: str | None = None, tool_frame: str | None = None,
               joints: Iterable[str] | None = None, virtual_seed: int | None = None,
               name: str | None = None, overwrite: bool = False,
               settings: Mapping | None = None) -> Cell:
        """Create a new cell folder.

        Parameters
        ----------
        path : path-like
            The folder; created. An existing empty folder is fine.
        robot : str, optional
            Built-in model name (``"ur10e"``, ``"irb2600"``, ``"kinova_gen3"``).
        model_file : path-like, optional
            A URDF or MDH table (.yaml), copied into ``config/``. Give robot or model_file.
        base_frame, tool_frame : str, optional
            Frames of the model the calibration runs between (model defaults if None).
        joints : list of str, optional
            Active joints (all movable joints if None).
        virtual_seed : int, optional
            Seed of the virtual cell; None for a real cell.
        name : str, optional
            Cell name (default: folder name).
        overwrite : bool
            Replace an existing *cell* folder (everything in it). A non-empty folder that is not
            a cell is never touched.
        settings : dict, optional
            A real cell's own settings (:func:`calibkit.cell_config.real_cell_sections`
            keywords: ``goal_mm``, ``instrument``, ``payload_kg`` ...); those not given are
            written as blanks (``null``). A virtual cell keeps the demo's defaults.
        """
        path = Path(path)
        if (robot is None) == (model_file is None):
            raise CellError("Give exactly one of robot= (a built-in name) or model_file= "
                            "(a URDF or MDH file).", where=str(path), fix="pass one of them.")
        if path.exists():
            if not path.is_dir():
                raise CellError("A file is in the way of the new cell folder.", where=str(path),
                                fix="choose another path.")
            partial = _is_partial_cell(path)
            if (path / "cell.yaml").exists() or partial:
                if not overwrite:
                    raise CellError("A cell already exists here." if not partial else
                                    "An interrupted `calibkit new` left a partial cell here.",
                                    where=str(path),
                                    fix="open it (Cell.open, `calibkit status`) or pass "
                                        "overwrite=True (--force) to replace it." if not partial
                                    else "pass overwrite=True (--force) to create it again.")
                try:
                    shutil.rmtree(path)
                except OSError as e:
                    raise CellError(f"Cannot replace the cell: {e.strerror} ({e.filename}).",
                                    where=str(path), fix="make the folder writable (or choose "
                                    "another path); nothing was changed if it is read-only."
                                    ) from None
            elif any(path.iterdir()):
                raise CellError("The folder is not empty and is not a cell.", where=str(path),
                                fix="choose a new or empty folder.")
        if robot is not None:
            source = str(robot)
            known = sorted(p.stem for p in (Path(__file__).parent / "robots").glob("*.*")
                           if p.suffix in (".yaml", ".yml", ".urdf"))
            if not re.fullmatch(r"[A-Za-z0-9_\-]+", source) or (known and source not in known):
                raise CellError(f"Unknown built-in robot {source!r}.",
                                fix=f"use one of {', '.join(known) or 'ur10e'}, or "
                                    "model_file= for your own URDF/MDH file.")
        else:
            model_file = Path(model_file)
            if not model_file.is_file():
                raise CellError("Model file not found.", where=str(model_file),
                                fix="give the path of a URDF or MDH table (.yaml).")
            source = f"config/{model_file.name}"
        spec = {"source": source, "base_frame": base_frame, "tool_frame": tool_frame,
                "joints": list(joints) if joints is not None else None}
        config = {
            "schema": CELL_SCHEMA, "name": name or path.resolve().name, "created": _now(),
            "calibkit_version": _version(), "robot": spec,
            "virtual": None if virtual_seed is None else {"seed": int(virtual_seed)},
            "site": {"customer": None, "robot_serial": None, "operator": None},
            "instruments": json.loads(json.dumps(DEFAULT_INSTRUMENTS)),
            "tolerances": dict(DEFAULT_TOLERANCES),
        }
        text = None
        if virtual_seed is None:  # a real cell: its own settings, blanks where not given
            from calibkit.cell_config import annotate_yaml, real_cell_sections

            sec = real_cell_sections(**(settings or {}))
            config["tolerances"]["accuracy_goal_mm"] = sec.pop("goal")
            config.update(sec)
            text = annotate_yaml(yaml.safe_dump(config, sort_keys=False))
        for sub in ("config", "raw", "steps"):
            (path / sub).mkdir(parents=True, exist_ok=True)
        if model_file is not None:
            atomic_write_bytes(path / source, model_file.read_bytes())
        atomic_write_bytes(path / "cell.yaml",
                           (text or yaml.safe_dump(config, sort_keys=False)).encode())
        return cls(path, config)

    @classmethod
    def open(cls, path: str | os.PathLike) -> Cell:
        """Open an existing cell folder; CellError if it is missing or cell.yaml is malformed."""
        path = Path(path)
        fix = f"create it with `calibkit new {path} --robot ur10e --virtual`."
        yml = path / "cell.yaml"
        if not path.is_dir():
            raise CellError("Cell folder not found.", where=str(path), fix=fix)
        if not yml.is_file():
            raise CellError("Not a cell folder (no cell.yaml).", where=str(path), fix=fix)
        # a broken cell.yaml of a real cell: never suggest `new` (with --force it deletes raw/)
        by_hand = ("fix the file by hand (or restore it from a backup); do not recreate the "
                   "cell: `calibkit new --force` would delete its raw data.")
        try:
            config = yaml.safe_load(yml.read_text(encoding="utf-8"))
        except (yaml.YAMLError, UnicodeDecodeError) as e:
            what, at = yaml_problem(e, yml)
            raise CellError(f"cell.yaml is not valid YAML: {what}.", where=at,
                            fix=by_hand) from None
        if not (isinstance(config, dict) and isinstance(config.get("robot"), dict)
                and isinstance(config["robot"].get("source"), str)):
            raise CellError("cell.yaml has no robot model (robot: {source: ...}).", where=str(yml),
                            fix=by_hand)
        v = config.get("virtual")
        if v is not None and not (isinstance(v, dict) and isinstance(v.get("seed", 0), int)
                                  and not isinstance(v.get("seed", 0), bool)
                                  and isinstance(v.get("sealed", ""), str)):
            raise CellError(f"cell.yaml's virtual section {v!r} is malformed: the seed must be "
                            "a whole number.", where=f"{yml}, virtual.seed", fix=by_hand)
        return cls(path, config)

    def __repr__(self) -> str:
        return f"Cell({str(self.path)!r})"

    # ---- configuration ------------------------------------------------------------------
    @property
    def name(self) -> str:
        return str(self.config.get("name") or self.path.name)

    @property
    def robot(self) -> dict:
        """The robot model spec: source, base_frame, tool_frame, joints."""
        return self.config["robot"]

    @property
    def virtual_seed(self) -> int | None:
        """Seed of the virtual cell, or None for a real cell (a course cell's sealed seed is
        unsealed with the course key: :mod:`calibkit.workflow.course.key`)."""
        v = self.config.get("virtual")
        if isinstance(v, dict) and "sealed" in v:
            from calibkit.workflow.course.key import sealed_payload

            return int(sealed_payload(self)["seed"])
        return int(v["seed"]) if isinstance(v, dict) and "seed" in v else None

    @property
    def sealed(self) -> bool:
        """A training course's cell: its seed and faults are sealed (never shown)."""
        v = self.config.get("virtual")
        return isinstance(v, dict) and "sealed" in v

    @property
    def scenario(self) -> str | None:
        """Training scenario of a virtual cell (see :mod:`calibkit.workflow.scenarios`), or None
        (also for a course cell, whose faults are sealed)."""
        v = self.config.get("virtual")
        return v.get("scenario") if isinstance(v, dict) else None

    @property
    def tolerances(self) -> dict:
        return {**DEFAULT_TOLERANCES, **(self.config.get("tolerances") or {})}

    @property
    def instruments(self) -> dict:
        return self.config.get("instruments") or {}

    @property
    def site(self) -> dict:
        """``customer``, ``robot_serial``, ``operator`` (None where blank)."""
        from calibkit.cell_config import site

        return site(self)

    @property
    def board(self) -> dict | None:
        """The hand-eye ChArUco board spec (squares, mm, dictionary), or None."""
        from calibkit.cell_config import board

        return board(self)

    @property
    def accuracy_goal_mm(self) -> float:
        """The accuracy goal, mm; CellError naming ``--goal-mm`` when blank."""
        from calibkit.cell_config import accuracy_goal_mm

        return accuracy_goal_mm(self)

    def declared_tool(self, keys: Iterable[str] | None = None) -> dict:
        """What is declared for the mounted tool (:func:`calibkit.cell_config.declared_tool`):
        the drawing's TCP and the controller's payload, mm / deg / kg, plus ``source``."""
        from calibkit.cell_config import declared_tool

        return declared_tool(self, keys)

    def model_source(self) -> str:
        """Built-in model name, or absolute path of the model file in ``config/``."""
        src = self.robot["source"]
        return str(self.path / src) if src.startswith("config/") else src

    def model_sha256(self) -> str:
        """sha256 of the model spec and model file: a change makes every step using it stale."""
        blob = json.dumps(self.robot, sort_keys=True).encode()
        src = self.model_source()
        if src != self.robot["source"] and Path(src).is_file():
            blob += Path(src).read_bytes()
        return sha256_bytes(blob)

    def model(self):
        """The nominal robot model, via :func:`calibkit.core.kinematics.load_model`."""
        from calibkit.core.kinematics import load_model  # lazy: cell.py does not need the math core
        r = self.robot
        return load_model(self.model_source(), base_frame=r.get("base_frame"),
                          tool_frame=r.get("tool_frame"), joints=r.get("joints"))

    # ---- raw data -----------------------------------------------------------------------
    def _raw_index(self) -> dict:
        p = self.path / "raw" / "index.json"
        if not p.exists():
            return {}
        try:
            idx = json.loads(p.read_bytes())
            return dict(idx["files"])
        except (ValueError, KeyError, TypeError) as e:
            raise CellError(f"raw/index.json is corrupted ({e}).", where=str(p),
                            fix="restore it from a backup; raw files are never rewritten."
                            ) from None

    def store_raw(self, name: str, data: bytes | str | os.PathLike,
                  source: str | None = None, meta: Mapping | None = None) -> Path:
        """Store raw data exactly as received, once.

        Parameters
        ----------
        name : str
            Relative name inside ``raw/`` (e.g. ``"tracker/run1.csv"``).
        data : bytes or path-like
            The content, or a file to copy.
        source : str, optional
            Where it came from (default: the file path, or ``"bytes"``).
        meta : mapping, optional
            Extra index fields (the step, kind and role of :mod:`calibkit.inputs`).

        Returns
        -------
        Path
            The stored (read-only) file. Storing identical content again is a no-op; different
            content under an existing name raises CellError (raw data is never overwritten).
        """
        _check_raw_name(name)
        if isinstance(data, (bytes, bytearray, memoryview)):
            content, src = bytes(data), source or "bytes"
        else:
            try:
                content = Path(data).read_bytes()
            except OSError as e:
                raise CellError(f"Cannot read the raw file ({e.strerror}).", where=str(data),
                                fix="check the path.") from None
            src = source or str(data)
        digest = sha256_bytes(content)
        dest = self.path / "raw" / name
        index = self._raw_index()
        if dest.exists():
            old = index.get(name, {}).get("sha256") or sha256_file(dest)
            if old != digest:
                raise CellError(f"Raw file {name!r} is already stored with different content "
                                f"(sha256 {old[:12]}, new {digest[:12]}).", where=str(dest),
                                fix="raw data is never overwritten: store the new data "
                                    "under a new name.")
            if name in index:
                return dest
        else:
            atomic_write_bytes(dest, content, mode=0o444)
        seq = 1 + max((int(v.get("seq", 0)) for v in index.values()), default=0)
        index[name] = {"sha256": digest, "size": len(content), "stored": _now(), "source": src,
                       "seq": seq,
                       **{k: v for k, v in (meta or {}).items() if v is not None}}
        atomic_write_json(self.path / "raw" / "index.json",
                          {"schema": RAW_INDEX_SCHEMA, "files": dict(sorted(index.items()))})
        return dest

    def raw_names(self) -> list[str]:
        """Names of the stored raw files, sorted."""
        return sorted(self._raw_index())

    def raw_info(self, name: str) -> dict:
        """Index entry of a raw file: sha256, size (bytes), stored (ISO UTC), source."""
        idx = self._raw_index()
        if name not in idx:
            raise CellError(f"Raw file {name!r} is not in this cell.", where=str(self.path / "raw"),
                            fix="store it first with cell.store_raw(name, data).")
        return idx[name]

    def raw_path(self, name: str) -> Path:
        """Path of a stored raw file."""
        self.raw_info(name)
        return self.path / "raw" / name

    def raw_sha256(self, name: str) -> str:
        """sha256 of a stored raw file, as recorded when it was stored."""
        return self.raw_info(name)["sha256"]

    # ---- step results -------------------------------------------------------------------
    def step_dir(self, step: str) -> Path:
        """Folder of a step's result and extra files (figures); created if needed."""
        _check_step(step)
        d = self.path / "steps" / step
        d.mkdir(parents=True, exist_ok=True)
        return d

    def _result_path(self, step: str) -> Path:
        _check_step(step)
        return self.path / "steps" / step / "result.json"

    def _result_sha(self, step: str) -> str | None:
        p = self._result_path(step)
        return sha256_file(p) if p.exists() else None

    def has_result(self, step: str) -> bool:
        """True if ``step`` has a result.json (readable or not)."""
        return self._result_path(step).exists()

    def require(self, step: str, for_step: str | None = None) -> Result:
        """The result of ``step``; CellError naming the notebook to run if it has not run."""
        if not self.has_result(step):
            who = f"Step {for_step} needs {step}" if for_step else f"Step {step} has not been run"
            raise CellError(f"{who}: run {notebook_for(step)} first.", where=f"cell {self.path}",
                            fix="run it (or `calibkit run CELL --step STEP`) and accept it.")
        return self.read_result(step)

    def upstream(self, step: str) -> dict[str, Result]:
        """Results ``step`` builds on: required ones (CellError if missing), optional if present."""
        _check_step(step)
        pre = PREREQUISITES[step]
        ups = {u: self.require(u, for_step=step) for u in pre.required}
        ups.update({u: self.read_result(u) for u in pre.optional if self.has_result(u)})
        return {u: ups[u] for u in STEPS if u in ups}

    def inputs_fingerprint(self, step: str) -> str:
        """sha256 of what ``step`` would be computed from now: the result.json of each of its
        prerequisites that is present (the sha256 a new result would record as its upstream)
        and the robot model.

        It changes exactly when a result of ``step`` written now would differ in provenance
        from one written earlier (re-collected data, re-mastering, another model), so
        sign-offs made against the old inputs (checklist ticks) can be recognised as such.
        The step's own raw files are not part of it: they are produced by the step itself.
        """
        _check_step(step)
        pre = PREREQUISITES[step]
        ups = {u: self._result_sha(u) for u in pre.required + pre.optional}
        blob = json.dumps({"upstream": {u: s for u, s in sorted(ups.items()) if s is not None},
                           "model": self.model_sha256()}, sort_keys=True).encode()
        return sha256_bytes(blob)

    def write_result(self, step: str, summary: Mapping, data: Mapping | None = None,
                     arrays: Mapping[str, Any] | None = None, inputs: Iterable[str] = (),
                     upstream=None, parameters: Mapping | None = None,
                     exports: Mapping[str, bytes] | None = None) -> Path:
        """Write a step's result atomically, with provenance.

        Parameters
        ----------
        step : str
            One of :data:`STEPS`.
        summary : dict
            Headline numbers, SI or with the unit as key suffix (``rms_mm``, ``max_deg``).
        data : dict, optional
            Further JSON-able content (numpy values are converted; nan/inf become null).
        arrays : dict of str to array_like, optional
            Numeric arrays, stored in an .npz beside result.json.
        inputs : iterable of str
            Names of raw files used (their sha256 is recorded).
        upstream : None, iterable of step names / Results, or dict {step: Result or sha256}
            Upstream results used. None: every prerequisite that is present (required ones must be).
            Passing the :class:`Result` objects actually read records exactly the version used.
        parameters : dict, optional
            The parameters the step ran with.
        exports : dict of str to bytes, optional
            Files the step exports beside its result (e.g. ``calibrated.urdf``), committed
            together with result.json and the arrays (:func:`calibkit.seal.commit`: all or
            none, sealed with their sha256 in ``seal.json``).

        Returns
        -------
        Path
            The result.json written.
        """
        if upstream is None:
            upstream = self.upstream(step)
        d = self.step_dir(step)
        if not isinstance(upstream, Mapping):
            upstream = {(u.step if isinstance(u, Result) else u): u for u in upstream}
        up_sha = {}
        for u, v in upstream.items():
            if isinstance(v, Result):
                up_sha[str(u)] = v.sha256
            elif isinstance(v, str) and re.fullmatch(r"[0-9a-f]{64}", v):
                up_sha[str(u)] = v
            else:
                up_sha[str(u)] = self.require(str(u), for_step=step).sha256
        record = {"step": step, "schema": SCHEMA,
                  "summary": to_jsonable(dict(summary), "summary"),
                  "data": to_jsonable(dict(data or {}), "data"),
                  "arrays": None,
                  "provenance": {"calibkit_version": _version(), "created": _now(),
                                 "inputs": {n: self.raw_sha256(n) for n in inputs},
                                 "upstream": up_sha, "model": self.model_sha256(),
                                 "programmes": seal.programmes(self.step_dir(step), exports or {}),
                                 "parameters": to_jsonable(dict(parameters or {}), "parameters")}}
        keep, files = None, {str(k): bytes(v) for k, v in (exports or {}).items()}
        if arrays:
            arrs = {}
            for k, v in arrays.items():
                a = np.asarray(v)
                if a.dtype.hasobject:
                    raise CellError(f"Array {k!r} of step {step} is not numeric.",
                                    where=f"arrays[{k!r}]",
                                    fix="pass numeric arrays only (other content goes in data=).")
                arrs[str(k)] = a
            buf = io.BytesIO()
            np.savez_compressed(buf, **arrs)
            blob = buf.getvalue()
            digest = sha256_bytes(blob)
            keep = f"arrays.{digest[:12]}.npz"
            files[keep] = blob
            record["arrays"] = {"file": keep, "sha256": digest}
        text = json.dumps(to_jsonable(record), indent=2, ensure_ascii=False, allow_nan=False)
        files["result.json"] = (text + "\n").encode("utf-8")
        # all outputs at once; the previous arrays file goes only once unreferenced
        seal.commit(d, files, remove=[p.name for p in d.glob("arrays.*.npz") if p.name != keep])
        return d / "result.json"

    def read_result(self, step: str) -> Result:
        """Read and validate a step's result (schema, step name, JSON, arrays hash)."""
        path = self._result_path(step)
        fix = f"re-run {notebook_for(step)} to write it again."
        seal.recover(path.parent)  # finish an interrupted commit of the step's outputs
        if not path.exists():
            raise CellError(f"Step {step} has not been run.", where=str(path),
                            fix=f"run {notebook_for(step)}.")
        blob = path.read_bytes()
        try:
            rec = json.loads(blob)
        except (ValueError, UnicodeDecodeError) as e:
            raise CellError(f"The result file is not valid JSON ({e}).", where=str(path),
                            fix=fix) from None
        if not isinstance(rec, dict) or rec.get("schema") != SCHEMA:
            found = rec.get("schema") if isinstance(rec, dict) else type(rec).__name__
            raise CellError(f"The result file is not a calibkit result (schema {found!r}, "
                            f"expected {SCHEMA!r}).", where=str(path), fix=fix)
        if rec.get("step") != step:
            raise CellError(f"The result file belongs to step {rec.get('step')!r}, not {step!r}.",
                            where=str(path), fix=fix)
        for key in ("summary", "data", "provenance"):
            if not isinstance(rec.get(key), dict):
                raise CellError(f"The result file has no {key!r} object.", where=str(path), fix=fix)
        arrays_file = None
        arr = rec.get("arrays")
        if arr is not None:
            name = arr.get("file") if isinstance(arr, dict) else None
            if not (isinstance(name, str) and re.fullmatch(r"arrays\.[0-9a-f]{12}\.npz", name)):
                raise CellError("The result file has a malformed 'arrays' entry.",
                                where=str(path), fix=fix)
            arrays_file = path.parent / name
            if not arrays_file.is_file():
                raise CellError("The arrays file of this result is missing.",
                                where=str(arrays_file), fix=fix)
            if sha256_file(arrays_file) != arr.get("sha256"):
                raise CellError(f"The arrays file steps/{step}/{name} was changed: it does not "
                                "match the sha256 in result.json.", where=str(arrays_file), fix=fix)
        seal.check(path.parent, step)  # result.json, arrays and exports as the step wrote them
        return Result(step, rec["summary"], rec["data"], rec["provenance"], path,
                      sha256_bytes(blob), arrays_file)

    # ---- status -------------------------------------------------------------------------
    def _status_of(self, step: str, memo: dict) -> StepStatus:
        if step in memo:
            return memo[step]
        memo[step] = StepStatus(step, "stale", {}, "circular upstream")  # guards hand-edited cycles
        if not self.has_result(step):
            memo[step] = StepStatus(step, "not run", {})
            return memo[step]
        try:
            res = self.read_result(step)
        except CellError as e:
            bad, why = seal.changed(self.step_dir(step)), e.what.rstrip('.')  # edited: say which
            why = why if why.startswith("Tampered") else f"result unreadable ({why})"
            memo[step] = StepStatus(step, "stale", {}, f"Tampered: {'; '.join(bad)}; {why}"
                                    if bad and not why.startswith("Tampered") else why)
            return memo[step]
        prov, reasons = res.provenance, []
        recorded = prov.get("upstream") or {}
        for up, sha in recorded.items():
            if up not in PREREQUISITES or not self.has_result(up):
                reasons.append(f"{up} result is missing")
            elif self._result_sha(up) != sha:
                reasons.append(f"{up} changed since {step} ran")
            elif (st := self._status_of(up, memo)).state == "stale":
                reasons.append(f"{up} is stale ({st.reason})")
        pre = PREREQUISITES[step]
        for up in pre.required + pre.optional:
            if up not in recorded and self.has_result(up):
                reasons.append(f"{up} has been run, {step} ran without it")
        index = self._raw_index()
        for name, sha in (prov.get("inputs") or {}).items():
            if name not in index:
                reasons.append(f"raw file {name} is missing")
            elif index[name]["sha256"] != sha:
                reasons.append(f"raw file {name} changed since {step} ran")
        reasons += seal.input_problems(self, prov)  # edited in place since it was stored
        reasons += seal.programme_problems(self.step_dir(step), prov)
        if seal.model_problem(self):
            reasons.append(seal.model_problem(self))
        elif prov.get("model") not in (None, self.model_sha256()):
            reasons.append(f"the robot model in cell.yaml changed since {step} ran")
        memo[step] = StepStatus(step, "stale" if reasons else "done", res.summary,
                                "; ".join(reasons) or None, prov.get("created"))
        return memo[step]

    def status(self) -> list[StepStatus]:
        """One :class:`StepStatus` per step in :data:`STEPS` order."""
        memo: dict = {}
        return [self._status_of(s, memo) for s in STEPS]

    def next_step(self) -> str | None:
        """The step to run next: the first stale one, else the first not run, else None."""
        rows = self.status()
        for state in ("stale", "not run"):
            for r in rows:
                if r.state == state:
                    return r.step
        return None

    def next_action(self) -> str:
        """What to do next, as a sentence."""
        step = self.next_step()
        if step is None:
            return f"all steps done: build the report with `calibkit report {self.path}`"
        row = {r.step: r for r in self.status()}[step]
        why = f"{step} is stale: {row.reason}" if row.state == "stale" else f"{step} not run"
        return f"run {notebook_for(step)} ({why})"
