"""CI sets DMN_REQUIRE_SHARED=1: the tests that need ../shared then fail instead of skipping without it."""
import pytest

from .helpers import missing_shared


@pytest.mark.parametrize("setting, outcome", [("1", pytest.fail.Exception), ("", pytest.skip.Exception)])
def test_a_missing_shared_folder_fails_only_where_ci_requires_it(monkeypatch, setting, outcome):
    monkeypatch.setenv("DMN_REQUIRE_SHARED", setting)
    with pytest.raises(outcome, match=r"^\.\./shared/weights is not here"):
        missing_shared("../shared/weights")
