"""``python -m warpfall.study.deploy`` (:func:`warpfall.study.deploy.cli.main`)."""

import sys

from warpfall.study.deploy.cli import main

sys.exit(main())
