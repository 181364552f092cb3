"""Experiment grids: cells x seeds of train-then-evaluate runs, resumable, local or on Ray.

Five modules, each importing only the ones before it (grid, stats <- report <- runner,
release):

- ``grid``: the schema of a grid YAML file and its parsing (``Grid``, ``Cell``, ``Table``,
  ``load_grid``, ``override``, ``validate``, ``METRICS``, ``ExperimentError``), and the layout
  of an experiment folder (``run_dir``, ``is_finished``, ``find_video``, ``load_experiment``).
- ``stats``: interval estimates from rliable (IQM, mean, a rate over episodes x runs,
  probability of improvement), each with its 95 % stratified bootstrap interval.
- ``report``: results.csv, stats.csv, results.md, figures and report.html from the finished
  runs (``build_report``), and the evaluation video of one run (``render_cell_video``).
- ``runner``: training and evaluating the cells x seeds (``run_cell``, ``plan``, ``run_grid``)
  on an executor of the ``EXECUTORS`` registry (``local`` processes or ``ray``).
- ``release``: a grid's finished runs without replay buffers or checkpoints, with its report
  rebuilt from them (``release``).
"""
