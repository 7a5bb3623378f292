"""``python scripts/check_end_rule.py``, the command committed results record: runs
``python -m warpfall.study.evaluation.end_rule``."""

import sys

from warpfall.study.evaluation.end_rule import main

if __name__ == "__main__":
    sys.exit(main())
