"""Write results/REPORT.md and results/training_curves.png from a finished study.

    python scripts/make_report.py [--runs runs] [--results results] [--policies policies]

The work is :mod:`warpfall.study.report.build`; this file is its command.
"""

from warpfall.study.report.build import main

if __name__ == "__main__":
    main()
