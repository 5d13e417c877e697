"""Training courses: a class of virtual trainee cells with sealed faults, the trainees' findings
and the trainer's grading against the truth.

- :mod:`calibkit.workflow.course.key` — the course key that seals a trainee cell's seed and faults;
- :mod:`calibkit.workflow.course.cells` — ``calibkit course new``: one sealed virtual cell per trainee
  and the trainer's key file (``COURSE/trainer/``);
- :mod:`calibkit.workflow.course.findings` — the findings record a trainee (or a commissioning engineer)
  writes with a step's result: what looked wrong, the suspected cause, the action taken;
- :mod:`calibkit.workflow.course.grading` — ``calibkit course grade``: faults found (at which step),
  false alarms, remedies, final errors against the virtual cell's truth; the class table and
  one PDF page per trainee (:mod:`calibkit.workflow.course.certificate`);
- :mod:`calibkit.workflow.course.cli` — the ``calibkit course`` and ``calibkit findings`` commands.

``docs/training.md`` is the trainer's guide.
"""
