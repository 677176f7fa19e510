"""The benchmark files in ../shared/problems: a test that needs them skips with the reason where
they are absent, and fails under CI (every spelling of a true CI)."""

import pytest


# -- the benchmark files under CI ------------------------------------------------------------------------
@pytest.mark.parametrize("value,fails", [("true", True), ("TRUE", True), ("1", True), ("yes", True), ("On", True),
                                         ("false", False), ("0", False), ("no", False), ("", False)])
def test_missing_benchmark_files_fail_under_ci_and_skip_elsewhere(monkeypatch, tmp_path, value, fails):
    import conftest

    monkeypatch.setattr(conftest, "PROBLEMS", tmp_path / "absent")
    monkeypatch.setenv("CI", value)
    with pytest.raises((pytest.fail.Exception, pytest.skip.Exception), match="benchmark files not found") as outcome:
        conftest.problems_dir()
    assert outcome.type is (pytest.fail.Exception if fails else pytest.skip.Exception)
    (tmp_path / "absent").mkdir()
    assert conftest.problems_dir() == tmp_path / "absent"
