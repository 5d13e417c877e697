"""The workflow shell above the steps: acquiring a step's files (real import or the virtual
operator), headless runs of a cell (``calibkit run``), and — as the package grows — checklists,
notebook helpers, the report builder, scenarios, sample data, the demo and the command line."""
