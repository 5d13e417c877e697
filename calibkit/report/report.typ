// calibkit report template: layout only. Every number and string arrives already formatted
// (and escaped) by calibkit.report; nothing here computes or rounds anything.

#let ck-accent = rgb("#1f4e79")
#let ck-state-colors = (
  "done": rgb("#2e7d32"),
  "stale": rgb("#e65100"),
  "not run": luma(120),
  "pass": rgb("#2e7d32"),
  "fail": rgb("#c62828"),
)
#let ck-verdict-colors = (
  "PASS": rgb("#2e7d32"),
  "FAIL": rgb("#c62828"),
  "NOT VALIDATED": rgb("#e65100"),
  "NOT CALIBRATED": rgb("#c62828"),
  "STALE": rgb("#e65100"),
)

#let report-setup(title: "", footer-text: "", body) = {
  set document(title: title, author: "calibkit")
  set page(
    paper: "a4",
    margin: (x: 2cm, top: 2.2cm, bottom: 2.4cm),
    footer: context {
      set text(size: 8pt, fill: luma(90))
      footer-text
      h(1fr)
      counter(page).display("1 / 1", both: true)
    },
  )
  set text(font: "Libertinus Serif", size: 10.5pt, lang: "en")
  set par(justify: false)
  show heading.where(level: 1): it => {
    set text(fill: ck-accent, size: 15pt)
    v(0.6em)
    it
    v(0.3em)
  }
  show heading.where(level: 2): set text(fill: ck-accent, size: 12pt)
  show heading.where(level: 2): set block(above: 1.0em, below: 0.6em)
  show raw: set text(font: "DejaVu Sans Mono", size: 7pt)
  set table(stroke: 0.5pt + luma(170), inset: (x: 5pt, y: 4pt))
  show table.cell.where(y: 0): set text(weight: "bold")
  show table: set text(size: 9pt)
  show figure.caption: set text(size: 8.5pt)
  show figure: set block(above: 1em, below: 1.2em)
  body
}

#let fill-line(value) = if value == none or value == [] {
  box(width: 1fr, stroke: (bottom: 0.5pt + luma(60)), height: 1.2em)[#text(size: 7pt, fill: luma(130))[not in cell.yaml: fill in]]
} else { value }

#let small(body) = { set text(size: 8.5pt); body }

// The first page. info: array of (label, value-or-none); none leaves a line to fill in by hand.
#let front-page(title: [], name: [], info: (), verdict: "", why: []) = {
  grid(
    columns: (1fr, auto),
    align: (left + bottom, right + bottom),
    [#text(size: 20pt, weight: "bold", fill: ck-accent, title) \ #text(size: 13pt, name)],
    box(inset: 7pt, radius: 3pt, stroke: 1.5pt + ck-verdict-colors.at(verdict, default: black),
        text(size: 15pt, weight: "bold", fill: ck-verdict-colors.at(verdict, default: black), verdict)),
  )
  v(0.3em)
  set text(size: 9pt)
  grid(
    columns: (3.2cm, 1fr, 3.2cm, 1fr),
    row-gutter: 0.55em,
    column-gutter: 0.4em,
    ..info.map(f => ([*#f.at(0)*], fill-line(f.at(1)))).flatten(),
  )
  v(0.3em)
  block(width: 100%, inset: 6pt, radius: 2pt,
        stroke: 1pt + ck-verdict-colors.at(verdict, default: black))[
    #text(weight: "bold", fill: ck-verdict-colors.at(verdict, default: black), verdict) -- #why]
}

#let sign-off() = {
  v(0.8em)
  v(1fr)
  block(breakable: false)[
  #text(weight: "bold", size: 9pt)[Sign-off]
  #table(
    columns: (1fr, 1fr, 1fr),
    inset: 6pt,
    text(size: 8pt)[Calibrated by: commissioning engineer (name, signature, date)],
    text(size: 8pt)[Checked by: quality / metrology (name, signature, date)],
    text(size: 8pt)[Accepted by the customer (name, signature, date)],
    box(height: 1.4cm), box(height: 1.4cm), box(height: 1.4cm),
  )]
}

#let state-label(state) = text(
  fill: ck-state-colors.at(state, default: black),
  weight: "bold",
  upper(state),
)

// rows: array of (step, title, state, headline)
#let summary-table(rows) = table(
  columns: (auto, auto, auto, 1fr),
  table.header([Step], [What], [State], [Headline]),
  ..rows.map(r => (r.at(0), r.at(1), state-label(r.at(2)), r.at(3))).flatten(),
)

#let stale-banner(reason) = block(
  width: 100%,
  inset: 8pt,
  radius: 2pt,
  fill: rgb("#fff3e0"),
  stroke: 1pt + ck-state-colors.at("stale"),
)[#text(weight: "bold", fill: ck-state-colors.at("stale"))[STALE] -- #reason]

#let step-section(step: [], title: [], state: "done", reason: none, meta: none, body) = {
  heading(level: 1)[#step #title]
  if state == "stale" { stale-banner(reason) }
  if meta != none { text(size: 8.5pt, fill: luma(80), meta) }
  body
}

// one verdict per block: two verdicts never run together on one line
#let verdict(ok, body) = block(above: 0.7em, below: 0.7em, text(
  weight: "bold",
  fill: if ok { ck-state-colors.at("done") } else { rgb("#c62828") },
)[#if ok [PASS] else [FAIL] -- #body])
