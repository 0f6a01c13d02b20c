"""Experiments of the paper, as programs that save arrays and their configuration.

* ``rangeguard.experiments.examples``  Examples 1 and 2 (Section IV).
* ``rangeguard.experiments.panda``     closed-loop Panda runs of scenarios S1–S3 and their metrics.
* ``rangeguard.experiments.reproduce`` the ``rangeguard reproduce`` pipeline (Table III, Figs. 5–7, report).

The library (``rangeguard`` and its task/simulator modules) never imports this package.
"""
