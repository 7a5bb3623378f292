"""The measured-episode protocol every job of the study shares (paper §III-C, §V).

- ``episodes``: fixed-pose episodes in batches, keyed so that free fall and every policy meet the
  same perturbations;
- ``passes``: free fall and several methods as blocks of one simulation;
- ``methods``: the evaluated actors (policy files, the multi-policy as one batched network) and
  :class:`~warpfall.study.protocol.methods.Method`; ``manifest``: a multi-policy folder's index;
- ``metrics``: ΔM, TΔM, TS, sΔM, fΔM and their bootstrap intervals (the math; the tables are
  :mod:`warpfall.study.evaluation.tables`);
- ``progress``: the progress bar of a batched simulation.
"""
