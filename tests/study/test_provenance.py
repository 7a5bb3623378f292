"""warpfall.provenance.command_line: the command recorded in every result's provenance."""

from __future__ import annotations

import sys
import types

from warpfall import provenance


def test_a_module_run_is_recorded_as_python_m(monkeypatch):
    # `python -m warpfall.study.evaluation.robustness --rows nominal`: argv[0] is the module file's
    # absolute path
    main = types.ModuleType("__main__")
    main.__spec__ = types.SimpleNamespace(name="warpfall.study.evaluation.robustness")
    monkeypatch.setitem(sys.modules, "__main__", main)
    monkeypatch.setattr(
        sys, "argv", ["/abs/path/warpfall/study/evaluation/robustness.py", "--rows", "nominal"]
    )
    assert provenance.command_line() == "python -m warpfall.study.evaluation.robustness --rows nominal"
    # a package's __main__ (`python -m lease.budget status`) is named by its package
    main.__spec__ = types.SimpleNamespace(name="lease.budget.__main__")
    monkeypatch.setattr(sys, "argv", ["/abs/lease/budget/__main__.py", "status"])
    assert provenance.command_line() == "python -m lease.budget status"


def test_a_script_run_keeps_its_path(monkeypatch):
    main = types.ModuleType("__main__")
    main.__spec__ = None  # `python evaluate.py ...`
    monkeypatch.setitem(sys.modules, "__main__", main)
    monkeypatch.setattr(sys, "argv", ["evaluate.py", "--all-poses"])
    assert provenance.command_line() == "python evaluate.py --all-poses"
    assert provenance.provenance("cpu")["command"] == "python evaluate.py --all-poses"
    monkeypatch.setattr(sys, "argv", [])
    assert provenance.command_line() == ""
