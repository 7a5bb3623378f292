"""The evaluation: every method against free fall on the paper's poses, and what is measured beyond.

- ``args``: ``evaluate.py``'s arguments, typed, and their checks before the simulator loads;
  ``cli``: ``evaluate.py``'s work (Table IV, Table III, the asymmetric table, heatmap replots);
  ``run``: the methods and free fall on the same (pose, episode) pairs; ``outputs``: its files
  (per-pose CSV, heatmaps, meta); ``tables``: the paper's tables as Markdown, CSV and JSON;
  ``cpu_sample``: the CPU default's poses;
- beyond the paper: ``asymmetric``, ``robustness``, ``overload`` (joint overload), ``oracle``
  (open-loop plans), ``sim2sim`` + ``sim2sim_report`` (MuJoCo C beside Warp), ``census`` +
  ``census_report`` (constraint rows and contacts), ``bench`` + ``profiling`` (speed), ``deploy/``
  (the multi-policy as one ONNX / TorchScript file), ``end_rule`` (training's end rule against the
  full free fall) and ``contact_sensitivity`` (the damage measure under other contact models).
"""
