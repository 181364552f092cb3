"""Experiment grids: cells x seeds of train-then-evaluate runs, resumable, local or on Ray.

Three modules, each importing only the ones before it (grid <- report <- runner):

- ``grid``: the schema of a grid YAML file and its parsing (``Grid``, ``Cell``, ``Table``,
  ``load_grid``, ``override``, ``validate``, ``METRICS``, ``ExperimentError``), and the layout
  of an experiment folder (``run_dir``, ``is_finished``, ``find_video``, ``load_experiment``).
- ``report``: results.csv, results.md, figures and report.html from the finished runs
  (``build_report``), and the evaluation video of one run (``render_cell_video``).
- ``runner``: training and evaluating the cells x seeds (``run_cell``, ``plan``, ``run_grid``)
  on an executor of the ``EXECUTORS`` registry (``local`` processes or ``ray``).
"""
