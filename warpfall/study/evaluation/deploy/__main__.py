"""``python -m warpfall.study.evaluation.deploy`` (:func:`warpfall.study.evaluation.deploy.cli.main`)."""

import sys

if __name__ == "__main__":  # not on import: walking the package's modules imports this one too
    from warpfall.study.evaluation.deploy.cli import main

    sys.exit(main())
