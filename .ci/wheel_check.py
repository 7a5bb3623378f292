"""CI: the installed wheel holds every module of the checkout and the robot model it loads.

Run by the fresh environment's Python from outside the checkout (``.ci/run``), so that ``warpfall``
and ``kernels`` resolve to the installed wheel, never to the sources:

    python .ci/wheel_check.py CHECKOUT
"""

from __future__ import annotations

import importlib
import sys
import sysconfig
from pathlib import Path


def source_modules(checkout: Path) -> list[str]:
    """Dotted names of every module of ``warpfall`` and ``kernels`` in the checkout."""
    names = []
    for package in ("warpfall", "kernels"):
        for path in sorted((checkout / package).rglob("*.py")):
            parts = path.relative_to(checkout).with_suffix("").parts
            names.append(".".join(parts[:-1] if parts[-1] == "__init__" else parts))
    return names


def main(checkout: Path) -> int:
    site = Path(sysconfig.get_paths()["purelib"]).resolve()
    bad = []
    names = source_modules(checkout)
    for name in names:
        try:
            module = importlib.import_module(name)
        except Exception as exc:  # a module missing from the wheel, or one that fails to import
            bad.append(f"{name}: {type(exc).__name__}: {exc}")
            continue
        if not Path(module.__file__).resolve().is_relative_to(site):
            bad.append(f"{name}: imported from {module.__file__}, not from the wheel in {site}")
    from warpfall import paths
    from warpfall.sim.robot import ModelFileError
    from warpfall.sim.usd_import import load_robot_builder

    if not paths.USD_PATH.resolve().is_relative_to(site):
        bad.append(f"the robot model is looked up at {paths.USD_PATH}, outside the wheel in {site}")
    try:
        bodies = load_robot_builder().body_count
    except ModelFileError as exc:
        bad.append(f"the robot model: {exc}")
    for line in bad:
        print(f"wheel check: {line}", file=sys.stderr)
    if bad:
        return 1
    print(f"wheel check: {len(names)} modules and the robot ({bodies} bodies) from {site}")
    return 0


if __name__ == "__main__":
    sys.exit(main(Path(sys.argv[1]).resolve()))
