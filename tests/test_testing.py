"""cosim/testing.py's one rule for a test that needs a compiled core: it runs where the core
is built; where it is not, it skips with the fix, and under CI=true it fails instead."""
import inspect

import pytest

from cosim import testing


def test_a_built_core_lets_the_test_run(monkeypatch):
    monkeypatch.setenv("CI", "true")
    testing.require_core(True, "libx_core.so")
    assert testing.needs_core(True, "libx_core.so")(len) is len


def test_a_missing_core_skips_with_the_fix(monkeypatch):
    monkeypatch.delenv("CI", raising=False)
    with pytest.raises(pytest.skip.Exception, match=r"^libx_core.so is not built: run "
                                                    r"'make fmus'$"):
        testing.require_core(False, "libx_core.so")


@pytest.mark.parametrize("ci", ["true", "false", ""])
def test_a_missing_core_fails_under_ci_only(monkeypatch, ci):
    monkeypatch.setenv("CI", ci)
    raised = pytest.fail.Exception if ci == "true" else pytest.skip.Exception
    with pytest.raises(raised, match=r"^libx_core.so is not built: run 'make fmus'"):
        testing.require_core(False, "libx_core.so")


def test_the_decorator_keeps_the_test_signature_and_applies_the_rule(monkeypatch):
    def test_with_fixture(tmp_path, kind):
        raise AssertionError("not run without the core")

    wrapped = testing.needs_core(False, "libx_core.so")(test_with_fixture)
    assert list(inspect.signature(wrapped).parameters) == ["tmp_path", "kind"]
    monkeypatch.setenv("CI", "true")
    with pytest.raises(pytest.fail.Exception, match="CI=true: a missing compiled core fails"):
        wrapped(tmp_path=None, kind="compiled")
    monkeypatch.setenv("CI", "")
    with pytest.raises(pytest.skip.Exception):
        wrapped(tmp_path=None, kind="compiled")
