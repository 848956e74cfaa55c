"""Reporting layer: the paper's figures (3-12), Table 3, metrics tables, CSV exports and the report.

- :mod:`nnpid.report.figures` draws Figures 3-12 of the paper from a
  :class:`~nnpid.experiment.Reproduction` (matplotlib ``Figure`` objects, no pyplot) and writes
  them as deterministic PNGs with :func:`~nnpid.report.figures.write_figures`.
- :mod:`nnpid.report.tables` renders Table 3 and the metrics tables (markdown) and exports runs,
  references and Table 3 as CSV with exact, deterministic float formatting;
  :mod:`nnpid.report.comparison` adds the paper comparison (reproduce, or Table 2's path).
- :mod:`nnpid.report.document` assembles ``report.md`` (:func:`~nnpid.report.document.write_report`)
  and :mod:`nnpid.report.html` renders it as a self-contained ``report.html``.
- :mod:`nnpid.report.outputs` writes all of the above into one output folder.
"""
