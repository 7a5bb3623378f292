"""``results/REPORT.md`` from the committed results: ``build`` writes it (``python
scripts/make_report.py``) from one section module per subject (``summary``, ``learning``,
``clusters``, ``asymmetric``, ``robustness``, ``overload``, ``sources``, ``convergence``) and
``runs``, what a run directory holds."""
