"""The checklist steps, one package each, in commissioning order.

``master`` (01), ``warmup`` (02), ``collect`` (03), ``identify`` (04), ``tcp_frames`` (05),
``payload`` (06), ``handeye`` (07), ``validate`` (08). Each has the same face: ``step.py`` (or
the package's step entry points: inputs from the cell → run → result → write), the analysis
modules it owns, and ``report.py`` (its section of the PDF). A step imports the cell, io and
core, never another step and never the simulator; steps meet through results in the cell.
"""
