"""The public surface DESIGN.md promises: every name importable, every CLI command registered."""

from __future__ import annotations

import subprocess
import sys

import pytest

import jaxtele as jt

DESIGN_NAMES = ["load_chain", "fk", "jacobian", "model_path", "darwin_arm_fk", "dls_ik",
                "prioritized_ik", "handover_dmp", "dmp_rollout", "JaxteleError"]


def test_every_name_in_all_exists():
    missing = [n for n in jt.__all__ if not hasattr(jt, n)]
    assert not missing
    assert len(set(jt.__all__)) == len(jt.__all__), "duplicate names in __all__"


@pytest.mark.parametrize("name", DESIGN_NAMES)
def test_design_public_names(name):
    assert name in jt.__all__ and callable(getattr(jt, name)) or isinstance(getattr(jt, name), type)


def test_subpackages_import_under_jaxtele():
    import importlib

    for mod in ["jaxtele.kinematics", "jaxtele.ik", "jaxtele.dmp", "jaxtele.arbitration",
                "jaxtele.retarget", "jaxtele.export", "jaxtele.runtime", "jaxtele.sim",
                "jaxtele.tuning", "jaxtele.parallel"]:
        importlib.import_module(mod)


def test_cli_lists_design_commands():
    from jaxtele.cli import build_parser

    sub = next(a for a in build_parser()._actions if a.dest == "command")
    for cmd in ["demo", "evaluate", "fit", "export", "run"]:
        assert cmd in sub.choices, cmd


def test_cli_bad_input_is_one_line_no_traceback(tmp_path):
    res = subprocess.run([sys.executable, "-m", "jaxtele.cli", "run", "--bundle",
                          str(tmp_path / "nope"), "--source", "synthetic", "--duration", "0.1"],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode != 0
    assert "Traceback" not in res.stderr
    assert res.stderr.strip().count("\n") == 0 and "error" in res.stderr
