import pytest
from click.testing import CliRunner

from dmn_bench.score_rank import main, spearman


def test_spearman_is_one_for_the_same_order_and_minus_one_for_the_reverse():
    assert spearman([1.0, 5.0, 3.0], [10.0, 30.0, 20.0]) == pytest.approx(1.0)
    assert spearman([1.0, 2.0, 3.0], [3.0, 2.0, 1.0]) == pytest.approx(-1.0)


@pytest.mark.parametrize(("args", "message"), [
    (["--scenes", "100000"], "--scenes must be >= 0 and <= 64, got 100000"),
    (["--scenes", "x"], "--scenes must be a number, got 'x'"),
    (["--seed", "-1"], "--seed must be >= 0 and <= 4294967295, got -1"),
])
def test_bad_options_are_one_line(args, message):
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 2
    assert message in result.output
