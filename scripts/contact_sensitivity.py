"""``python scripts/contact_sensitivity.py``, the command docs/SENSITIVITY.md records: runs
``python -m warpfall.study.evaluation.contact_sensitivity``."""

import sys

from warpfall.study.evaluation.contact_sensitivity import main

if __name__ == "__main__":
    sys.exit(main())
