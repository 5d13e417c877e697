"""Guided-workflow widgets: the step checklists that gate "Accept", and the cell dashboard.

Every step notebook opens with its checklist (``checklist = ui.checklist(cell, "04_identify")``),
written from the field guide's rules (:data:`STEP_CHECKLISTS`). Items are of two kinds:

- **manual** — the engineer ticks them ("mechanical check done, no loose bolts");
- **automatic** — computed from the cell and the step's results ("touches ≥ 45° apart" from the
  TCP fit, "instrument ~10× more accurate than the accuracy goal" from ``cell.instruments`` and
  ``cell.tolerances``). They are re-evaluated whenever the notebook hands over new facts
  (:meth:`Checklist.update`), so the top-of-notebook checklist fills in as the step runs.

At the end of the notebook the result is written through an Accept gate
(:meth:`Checklist.accept`): its button stays disabled until every item is ticked and every
one of the step's own verdicts is true; clicking it runs the callback that writes the result.
The ticks, their notes and the acceptance are kept in ``steps/<step>/checklist.json`` (written
atomically), so reopening the notebook shows them again. Each manual tick records the fingerprint
of the step's inputs it was made against (:meth:`calibkit.cell.Cell.inputs_fingerprint`: the
upstream results and the robot model). When the inputs change — 03 re-collected, so 04 now sees
other data — the old tick no longer counts: it is shown as "ticked for earlier data — re-confirm"
(state ``↻``) and Accept stays disabled until the engineer ticks it again.

Headless runs (the executed-notebook tests, ``make demo``, ``calibkit run``) have nobody to
tick or click: when ``$CALIBKIT_AUTO_ACCEPT`` is ``"1"`` — or, if it is unset, when
``$CALIBKIT_SMOKE`` is set at all (the harness sets it to ``"0"`` or ``"1"``; an engineer's
JupyterLab does not) — the manual items are ticked with the note
``"ticked automatically (headless run)"`` and Accept is clicked programmatically. A gate that is
still blocked then (a failing verdict or automatic item) raises :class:`CalibkitError` naming
what failed, so a headless run stops at the step that failed instead of further on.

Widgets do not render in exported HTML/PDF, so every view here also carries a static
``text/html`` table and a plain-text form in its display bundle.
"""

from __future__ import annotations

import html
import json
from pathlib import Path
from typing import Any, Callable, Mapping


from calibkit.cell import STEP_TITLES, atomic_write_json
from calibkit.core.errors import CalibkitError

__all__ = ["Item", "STEP_CHECKLISTS", "Checklist", "Gate", "Dashboard", "checklist",
           "dashboard", "headless", "SAFETY_ITEMS", "confirmations", "HEADLESS_NOTE", "CHECKLIST_SCHEMA",
           "instrument_accuracy_ratio", "identify_verdicts", "fit_poses"]

from calibkit.workflow.checklist_items import (  # noqa: F401 (the checklist's face)
    CHECKLIST_SCHEMA, CONDITION_MAX, DEFAULT_TRACKER_RANGE_M, HEADLESS_NOTE, INSTRUMENT_RATIO_MIN,
    MIN_TOUCH_ANGLE_DEG, SAFETY_ITEMS, STEP_CHECKLISTS, Item, _now, confirmations, fit_poses,
    headless, identify_verdicts, instrument_accuracy_ratio)


# ------------------------------------------------------------------------------ checklist
def _widgets():
    import ipywidgets
    return ipywidgets


class Checklist:
    """A step's checklist, its widgets and its state in ``steps/<step>/checklist.json``.

    Parameters
    ----------
    cell : calibkit.cell.Cell
    step : str
        One of the keys of :data:`STEP_CHECKLISTS`.
    items : list of Item, optional
        Override the step's items (tests).
    auto_accept : bool, optional
        Headless behaviour (default :func:`headless`): tick manual items with
        :data:`HEADLESS_NOTE` and click Accept programmatically.
    facts : keyword arguments
        Initial facts for the automatic items (see :meth:`update`).
    """

    def __init__(self, cell, step: str, items: list[Item] | None = None,
                 auto_accept: bool | None = None, **facts):
        if step not in STEP_CHECKLISTS and items is None:
            raise CalibkitError(f"No checklist for step {step!r}.",
                                fix=f"use one of {', '.join(STEP_CHECKLISTS)}.")
        self.cell, self.step = cell, step
        self.items = list(items if items is not None else STEP_CHECKLISTS[step])
        self.auto_accept = headless() if auto_accept is None else bool(auto_accept)
        self.facts: dict = {}
        self.path = cell.step_dir(step) / "checklist.json"
        self.state = self._load()
        self._fp_cache: tuple | None = None
        self._gates: list[Gate] = []
        self._auto: dict[str, tuple[bool | None, str]] = {}
        w = _widgets()
        self._boxes = {}
        for it in self.items:
            box = w.Checkbox(value=False, description=it.text, indent=False,
                             layout=w.Layout(width="auto"), disabled=not it.manual,
                             tooltip=it.why)
            if it.manual:
                box.value = self.is_ticked(it.key)  # a tick for earlier data shows unticked
                box.observe(lambda ch, key=it.key: self._on_tick(key, ch["new"]), names="value")
            self._boxes[it.key] = box
        self._notes = {it.key: w.HTML() for it in self.items}
        self.widget = w.VBox([w.HTML(f"<b>Checklist · {html.escape(STEP_TITLES.get(step, step))}"
                                     "</b>")]
                             + [w.HBox([self._boxes[it.key], self._notes[it.key]])
                                for it in self.items])
        if self.auto_accept:
            confirmed, operator = confirmations()
            for it in self.items:
                if not it.manual or self.is_ticked(it.key):
                    continue
                if it.key in SAFETY_ITEMS and cell.virtual_seed is None:
                    # a script never attests a real cell's safety: only the operator does
                    if "all" in confirmed or it.key in confirmed:
                        self.tick(it.key, note=f"confirmed by {operator or 'the operator'} "
                                  "for a headless run (--confirm)", by=f"operator:{operator}")
                    continue
                self.tick(it.key, note=HEADLESS_NOTE, by="headless")
        self.update(**facts)

    # ---- state ------------------------------------------------------------------------
    def _load(self) -> dict:
        empty = {"schema": CHECKLIST_SCHEMA, "step": self.step, "items": {}, "accepted": None}
        if not self.path.exists():
            return empty
        try:
            st = json.loads(self.path.read_bytes())
            if st.get("schema") != CHECKLIST_SCHEMA or st.get("step") != self.step:
                raise ValueError("not a checklist of this step")
            st.setdefault("items", {})
            st.setdefault("accepted", None)
            return st
        except (ValueError, UnicodeDecodeError, AttributeError) as e:
            raise CalibkitError(f"The checklist file is unreadable ({e}).", where=str(self.path),
                                fix="delete it and tick the checklist again.") from None

    def _save(self) -> None:
        atomic_write_json(self.path, self.state)

    def _stat_key(self) -> tuple:
        """What the inputs fingerprint depends on, cheaply (os.stat, no hashing)."""
        from calibkit.cell import PREREQUISITES

        pre = PREREQUISITES.get(self.step)
        paths = [self.cell.path / "cell.yaml"]
        if pre is not None:
            paths += [self.cell.path / "steps" / u / "result.json"
                      for u in pre.required + pre.optional]
        src = self.cell.model_source()
        if src != self.cell.robot["source"]:
            paths.append(Path(src))
        key = []
        for p in paths:
            try:
                st = p.stat()
                key.append((str(p), st.st_mtime_ns, st.st_size, st.st_ino))
            except OSError:
                key.append((str(p), None))
        return tuple(key)

    @property
    def inputs_fingerprint(self) -> str | None:
        """The step's current inputs fingerprint (:meth:`calibkit.cell.Cell.inputs_fingerprint`),
        recomputed only when an input file changed; None for a step the cell does not know
        (a test checklist)."""
        from calibkit.cell import PREREQUISITES

        if self.step not in PREREQUISITES:
            return None
        key = self._stat_key()
        if self._fp_cache is None or self._fp_cache[0] != key:
            self._fp_cache = (key, self.cell.inputs_fingerprint(self.step))
        return self._fp_cache[1]

    def _on_tick(self, key: str, value: bool) -> None:
        if self.is_ticked(key) != bool(value):
            self.state["items"][key] = {"ticked": bool(value), "by": "engineer", "note": "",
                                        "time": _now(), "inputs": self.inputs_fingerprint}
            self._save()
        self._refresh()

    def tick(self, key: str, value: bool = True, note: str = "", by: str = "engineer") -> None:
        """Tick (or untick) a manual item, recording who and why in checklist.json."""
        item = self._item(key)
        if not item.manual:
            raise CalibkitError(f"{item.text!r} is automatic: it is computed, not ticked.",
                                where=f"{self.step} checklist", fix="hand the facts over "
                                "with checklist.update(...).")
        self.state["items"][key] = {"ticked": bool(value), "by": by, "note": note, "time": _now(),
                                    "inputs": self.inputs_fingerprint}
        self._save()
        box = self._boxes[key]
        if box.value != bool(value):
            box.value = bool(value)  # the observer sees no change in state: nothing rewritten
        self._refresh()

    def _item(self, key: str) -> Item:
        for it in self.items:
            if it.key == key:
                return it
        raise CalibkitError(f"No item {key!r} in the {self.step} checklist.",
                            fix=f"use one of {', '.join(i.key for i in self.items)}.")

    def update(self, **facts) -> "Checklist":
        """Hand over facts for the automatic items and re-evaluate them.

        Facts used: ``range_m`` (largest tracker-to-target distance, m), ``q_fit`` / ``q_test``
        ((N, n) joint positions of the fitting and hold-out poses, rad),
        ``condition_number``, ``min_angle_deg`` (smallest angle between TCP touches),
        ``motion_diagnostics`` (:func:`calibkit.steps.handeye.diagnose_motions` of the hand-eye poses).
        """
        self.facts.update({k: v for k, v in facts.items() if v is not None})
        for it in self.items:
            if not it.manual:
                ok, note = it.auto(self.cell, self.facts)
                self._auto[it.key] = (None if ok is None else bool(ok), note)
                rec = {"ticked": bool(ok), "by": "automatic", "note": note}
                if self.state["items"].get(it.key, {}) | {"time": None} != rec | {"time": None}:
                    self.state["items"][it.key] = rec | {"time": _now()}
                    self._save()
        self._refresh()
        return self

    def is_ticked(self, key: str) -> bool:
        """True when the item is ticked against the step's current inputs (manual) or
        computed true (automatic). A tick made for earlier inputs is not."""
        it = self._item(key)
        if it.manual:
            rec = self.state["items"].get(key, {})
            return bool(rec.get("ticked")) and rec.get("inputs") == self.inputs_fingerprint
        return self._auto.get(key, (None, ""))[0] is True

    def ticked_for_earlier_data(self, key: str) -> bool:
        """True when a manual item was ticked, but against inputs that have changed since
        (or before fingerprints were recorded): it must be re-confirmed."""
        it = self._item(key)
        rec = self.state["items"].get(key, {})
        return (it.manual and bool(rec.get("ticked"))
                and rec.get("inputs") != self.inputs_fingerprint)

    def missing(self) -> list[str]:
        """Texts of the items not ticked yet (including ticks for earlier data)."""
        return [it.text for it in self.items if not self.is_ticked(it.key)]

    @property
    def complete(self) -> bool:
        return not self.missing()

    def rows(self) -> list[dict]:
        """One dict per item: ``key``, ``text``, ``kind``, ``state`` (✔ / ✘ / pending, or ↻
        for a manual tick made for earlier data), ``note``."""
        out = []
        for it in self.items:
            rec = self.state["items"].get(it.key, {})
            if it.manual and self.ticked_for_earlier_data(it.key):
                state = "↻"
                was = f"{rec.get('by', '?')} {rec.get('time') or ''}".strip()
                note = (f"ticked for earlier data — re-confirm (was ticked by {was}"
                        + (f": {rec['note']}" if rec.get("note") else "") + ")")
            elif it.manual:
                state = "✔" if rec.get("ticked") else "✘"
                note = rec.get("note") or ("" if rec.get("ticked") else "to tick")
            else:
                ok, note = self._auto.get(it.key, (None, ""))
                state = {True: "✔", False: "✘", None: "pending"}[ok]
            out.append({"key": it.key, "text": it.text, "kind": "manual" if it.manual else
                        "automatic", "state": state, "note": note})
        return out

    def _refresh(self) -> None:
        for r in self.rows():
            if r["kind"] == "automatic":
                self._boxes[r["key"]].value = r["state"] == "✔"
            colour = {"✔": "green", "✘": "#b00", "pending": "#888", "↻": "#c60"}[r["state"]]
            self._notes[r["key"]].value = (f"<span style='color:{colour}'>"
                                           f"{html.escape(r['note'])}</span>")
        for g in self._gates:
            g._refresh()

    # ---- the gate -----------------------------------------------------------------------
    def accept(self, write: Callable[[], Any], verdicts: Mapping[str, bool] | None = None,
               label: str = "Accept", findings=None, **facts) -> "Gate":
        """The Accept gate: a button enabled only when the checklist is complete and every
        verdict is true; clicking it calls ``write()`` (which writes the result).

        Parameters
        ----------
        write : callable
            ``write() -> any``; its return value is shown under the button.
        verdicts : dict of str to bool, optional
            The step's own verdicts ({"mastered": True, ...}).
        label : str
            Button text.
        findings : dict or str, optional
            The engineer's findings (what looked wrong; suspected cause; action taken:
            :func:`calibkit.workflow.course.findings.parse`), written with the result
            (``steps/<step>/findings.json``) when it is accepted.
        facts : keyword arguments
            Passed to :meth:`update` first.

        Returns
        -------
        Gate
            Headless (:attr:`auto_accept`): already clicked. Raises CalibkitError if it
            cannot be accepted then.
        """
        if facts:
            self.update(**facts)
        if findings is not None:  # checked now, written with the result
            from calibkit.workflow.course import findings as _findings

            parsed, inner = _findings.parse(findings), write

            def write():
                value = inner()
                _findings.record(self.cell, self.step, parsed)
                return value
        gate = Gate(self, write, dict(verdicts or {}), label)
        self._gates.append(gate)
        gate._refresh()
        if self.auto_accept:
            if not gate.allowed:
                unsafe = [it.key for it in self.items
                          if it.key in SAFETY_ITEMS and not self.is_ticked(it.key)]
                fix = ("a headless run does not tick a real cell's safety items: do them, then "
                       f"confirm with `calibkit run {self.cell.path} --confirm "
                       f"{','.join(unsafe)} --operator NAME` (or tick them in the notebook)"
                       if unsafe else "fix what the step reports and run the notebook again")
                raise CalibkitError(f"The {self.step} result cannot be accepted: "
                                    + "; ".join(gate.blockers()) + ".",
                                    where=f"{self.path}", fix=fix + ".")
            gate.button.click()
            if gate.error is not None:
                raise gate.error
        return gate

    def _record_acceptance(self, verdicts: dict) -> None:
        self.state["accepted"] = {"time": _now(), "headless": self.auto_accept,
                                  "verdicts": verdicts, "inputs": self.inputs_fingerprint,
                                  "items": {r["key"]: r["state"] == "✔" for r in self.rows()}}
        self._save()

    # ---- display ------------------------------------------------------------------------
    def to_html(self) -> str:
        """Static table of the items and their state (for exported HTML/PDF)."""
        acc = self.state.get("accepted")
        body = "".join(f"<tr><td>{r['state']}</td><td>{html.escape(r['text'])}</td>"
                       f"<td>{r['kind']}</td><td>{html.escape(r['note'])}</td></tr>"
                       for r in self.rows())
        foot = (f"<p>accepted {html.escape(acc['time'])}</p>" if acc else "")
        return (f"<table><caption>Checklist · {html.escape(STEP_TITLES.get(self.step, self.step))}"
                "</caption><thead><tr><th></th><th>item</th><th>kind</th><th>note</th></tr>"
                f"</thead><tbody>{body}</tbody></table>{foot}")

    def __repr__(self) -> str:
        lines = [f"Checklist {self.step} ({'complete' if self.complete else 'incomplete'})"]
        lines += [f"  [{r['state']}] {r['text']}" + (f" — {r['note']}" if r["note"] else "")
                  for r in self.rows()]
        return "\n".join(lines)

    def _repr_html_(self) -> str:
        return self.to_html()

    def _repr_mimebundle_(self, include=None, exclude=None):
        return _bundle(self.widget, self.to_html(), repr(self))


def _bundle(widget, static_html: str, text: str) -> dict:
    data = dict(widget._repr_mimebundle_() or {})
    data["text/html"] = static_html
    data["text/plain"] = text
    return data


class Gate:
    """The Accept button of a :class:`Checklist` (made by :meth:`Checklist.accept`)."""

    def __init__(self, checklist: Checklist, write, verdicts: dict, label: str):
        w = _widgets()
        self.checklist, self.write, self.verdicts = checklist, write, verdicts
        self.button = w.Button(description=label, button_style="success", icon="check",
                               disabled=True)
        self.status = w.HTML()
        self.output = w.Output()
        self.done = False
        self.value: Any = None
        self.error: BaseException | None = None
        self.button.on_click(self._on_click)
        self.widget = w.VBox([w.HBox([self.button, self.status]), self.output])

    def blockers(self) -> list[str]:
        """Why the gate is closed: unticked items and failing verdicts."""
        cl = self.checklist
        out = [(f"ticked for earlier data, re-confirm: {it.text}"
                if cl.ticked_for_earlier_data(it.key) else f"not ticked: {it.text}")
               for it in cl.items if not cl.is_ticked(it.key)]
        out += [f"verdict failed: {k}" for k, v in self.verdicts.items() if not v]
        return out

    @property
    def allowed(self) -> bool:
        return not self.done and not self.blockers()

    def _refresh(self) -> None:
        self.button.disabled = not self.allowed
        if self.done:
            self.status.value = "<span style='color:green'>accepted: result written</span>"
        elif self.blockers():
            self.status.value = ("<span style='color:#b00'>" + "<br>".join(
                html.escape(b) for b in self.blockers()) + "</span>")
        else:
            self.status.value = "ready to accept"

    def _on_click(self, _button=None) -> None:
        if not self.allowed:  # a click on a disabled button (programmatic) does nothing
            return
        self.button.disabled = True
        try:
            self.value = self.write()
        except BaseException as e:  # shown, and re-raised for headless runs
            self.error = e
            self.status.value = f"<span style='color:#b00'>failed: {html.escape(str(e))}</span>"
            self.button.disabled = False
            return
        self.done = True
        self.checklist._record_acceptance({k: bool(v) for k, v in self.verdicts.items()})
        self._refresh()
        if self.value is not None:
            with self.output:
                from IPython.display import display
                display(self.value)

    def to_html(self) -> str:
        """Static form: verdicts, blockers and whether it was accepted."""
        rows = "".join(f"<tr><td>{'✔' if v else '✘'}</td><td>{html.escape(k)}</td></tr>"
                       for k, v in self.verdicts.items())
        state = ("accepted: result written" if self.done else
                 "not accepted: " + html.escape("; ".join(self.blockers()) or "waiting for a click"))
        val = ""
        if self.done and self.value is not None:
            v = self.value
            val = v._repr_html_() if hasattr(v, "_repr_html_") else f"<pre>{html.escape(repr(v))}</pre>"
        return (f"{self.checklist.to_html()}"
                f"<table><caption>Accept · {html.escape(self.checklist.step)}: verdicts</caption>"
                f"<tbody>{rows}</tbody></table><p><b>{state}</b></p>{val}")

    def __repr__(self) -> str:
        lines = [f"Accept {self.checklist.step}: " + ("accepted, result written" if self.done else
                                                     "not accepted")]
        lines += [f"  [{'✔' if v else '✘'}] {k}" for k, v in self.verdicts.items()]
        lines += [f"  blocked: {b}" for b in ([] if self.done else self.blockers())]
        return "\n".join(lines + [repr(self.checklist)])

    def _repr_html_(self) -> str:
        return self.to_html()

    def _repr_mimebundle_(self, include=None, exclude=None):
        return _bundle(self.widget, self.to_html(), repr(self))


def checklist(cell, step: str, **facts) -> Checklist:
    """The checklist of ``step`` on ``cell`` (shown when it is the cell's last expression)."""
    return Checklist(cell, step, **facts)


# ------------------------------------------------------------------------------ dashboard
_VERDICT_KEYS = ("mastered", "warm", "meets_goal", "meets_accuracy_goal",
                 "meets_repeatability_goal", "physically_consistent", "verdict", "touch_verdict",
                 "gap_flagged", "shift_fit_consistent")


class Dashboard:
    """Every step done / stale / not run, its headline numbers, verdicts and what to do next."""

    def __init__(self, cell):
        self.cell = cell
        self.rows = []
        for s in cell.status():
            summ = s.summary or {}
            from calibkit.headlines import headline
            from calibkit.core.numbers import plain

            verdicts = [f"{k}={summ[k]}" for k in _VERDICT_KEYS if k in summ]
            cl = cell.path / "steps" / s.step / "checklist.json"
            accepted = None
            if cl.exists():
                try:
                    acc = json.loads(cl.read_bytes()).get("accepted")
                    accepted = bool(acc)
                    if acc and acc.get("inputs") != cell.inputs_fingerprint(s.step):
                        accepted = "earlier"  # signed off against inputs that changed since
                except (ValueError, UnicodeDecodeError, AttributeError):
                    accepted = None
            self.rows.append({"step": s.step, "title": STEP_TITLES.get(s.step, ""),
                              "state": s.state, "headline": plain(headline(s.step, summ)),
                              "verdicts": ", ".join(verdicts),
                              "checklist": {True: "accepted", False: "open", None: "",
                                            "earlier": "accepted for earlier data"}[accepted],
                              "reason": s.reason or "", "notebook": s.notebook})
        self.next_action = cell.next_action()
        w = _widgets()
        self.widget = w.HTML(self.to_html())

    def to_html(self) -> str:
        colour = {"done": "#dfd", "stale": "#ffd9a0", "not run": "#eee"}
        head = "".join(f"<th>{h}</th>" for h in ("step", "", "state", "headline numbers",
                                                  "verdicts", "checklist", "why"))
        body = "".join(
            f"<tr style='background:{colour.get(r['state'], '#fff')}'><td>{r['step']}</td>"
            f"<td>{html.escape(r['title'])}</td><td>{r['state']}</td>"
            f"<td>{html.escape(r['headline'])}</td><td>{html.escape(r['verdicts'])}</td>"
            f"<td>{r['checklist']}</td><td>{html.escape(r['reason'])}</td></tr>"
            for r in self.rows)
        return (f"<table><caption>Cell {html.escape(str(self.cell.name if hasattr(self.cell, 'name') else self.cell.path))}"
                f"</caption><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"
                f"<p><b>Next:</b> {html.escape(self.next_action)}</p>")

    def __repr__(self) -> str:
        lines = [f"{r['step']:<14} {r['state']:<8} {r['headline']}"
                 + (f" | {r['verdicts']}" if r["verdicts"] else "")
                 + (f" | {r['reason']}" if r["reason"] else "") for r in self.rows]
        return "\n".join(lines + [f"next: {self.next_action}"])

    def _repr_html_(self) -> str:
        return self.to_html()

    def _repr_mimebundle_(self, include=None, exclude=None):
        return _bundle(self.widget, self.to_html(), repr(self))


def dashboard(cell) -> Dashboard:
    """The cell dashboard (:class:`Dashboard`), built from ``cell.status()`` and
    ``cell.next_action()``."""
    return Dashboard(cell)
