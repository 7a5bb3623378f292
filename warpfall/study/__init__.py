"""The paper's study, one subpackage per job, each importing only from the ones before it:

- ``protocol``: the measured episode (fixed poses, paired perturbations), several passes in one
  simulation, the evaluated actors (:class:`~warpfall.study.protocol.methods.Method`) and the
  metrics (ΔM, TΔM, TS and their bootstrap intervals);
- ``clustering``: the free-fall study and the K-means clustering of its poses;
- ``training``: ``train.py``'s work (its arguments, scenarios, run directories, learning variants
  and randomisation);
- ``evaluation``: ``evaluate.py``'s work and its files, and the experiments beyond the paper
  (asymmetric poses, robustness, joint overload, the oracle, sim-to-sim, the census, the bench,
  the deployable multi-policy);
- ``report``: ``results/REPORT.md`` from what the others wrote.

The modules ``bench``, ``deploy``, ``freefall``, ``oracle``, ``robustness`` and ``sim2sim`` here only
run their new homes' command lines under the names that committed results record.
"""
